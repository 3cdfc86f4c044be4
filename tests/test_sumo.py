"""The SUMO backend and `bridge run`: equivalence with the standalone world, values read
back from SUMO, mixed traffic, flows, 1000-vehicle insertion, errors mid-run."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

import bridge.sumo.backend as sumo_module
from bridge.cli import main
from bridge.core.units import sumo_to_model
from bridge.experiments.equivalence import relative_error
from bridge.sim.coupling import Coupling
from bridge.sim.recording import TRACE_SCHEMA
from bridge.sumo.backend import SumoBackend
from bridge.sumo.scenario import load_scenario, resolve

libsumo = sumo_module.libsumo  # the tests look at SUMO directly, through the adapter's import
ROOT = Path(__file__).resolve().parents[1]


def copy_scenario(tmp_path: Path, name: str = "polygon") -> Path:
    """The scenario with its net in a scratch tree of the same layout; returns the cfg."""
    (tmp_path / "scenarios").mkdir()
    (tmp_path / "nets").mkdir()
    for f in (ROOT / "scenarios").glob(f"{name}.*"):
        (tmp_path / "scenarios" / f.name).write_bytes(f.read_bytes())
    net = "crossing" if name == "crossing" else "polygon"
    net_file = f"{net}.net.xml"
    (tmp_path / "nets" / net_file).write_bytes((ROOT / "nets" / net_file).read_bytes())
    return tmp_path / "scenarios" / f"{name}.sumocfg"


def edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, (old, path)
    path.write_text(text.replace(old, new))


def learners_xml(n: int, type_id: str = "autonomous", depart: float = 0.0, prefix: str = "") -> str:
    return "\n".join(
        f'    <vehicle id="{prefix}{i}" type="{type_id}" route="depot" depart="{depart}" '
        'departSpeed="0" departPos="free"/>'
        for i in range(n)
    )


def write_routes(cfg: Path, body: str) -> None:
    (cfg.parent / "polygon.rou.xml").write_text(
        f'<routes>\n    <route id="depot" edges="depot"/>\n{body}\n</routes>\n'
    )


def small_polygon(tmp_path: Path, n: int = 10) -> Path:
    cfg = copy_scenario(tmp_path)
    write_routes(cfg, learners_xml(n))
    return cfg


def coupled_steps(run, steps: int) -> tuple[Coupling, list]:
    """A closed SUMO-coupled run of ``steps`` steps: the coupling and its records."""
    backend = SumoBackend(run)
    c = None
    try:
        c = Coupling(backend, run.config)
        return c, [c.step() for _ in range(steps)]
    finally:
        (c or backend).close()


# -- equivalence -----------------------------------------------------------------------


def test_run_equals_the_standalone_world(tmp_path):
    """Same seed, same parameters: the co-simulation follows the kinematic world.

    Ten cars in the 5000 x 5000 square (as the issue suggests): they agree to ~1e-13
    over 2000 steps. With 50 cars the faithful model's close encounters amplify the
    one-ulp round-off of the metre/degree conversion until it is O(1) after ~250 steps
    (the kinematic world does the same against itself; README).
    """
    cfg = small_polygon(tmp_path, n=10)
    sumo_out, kin_out = tmp_path / "sumo", tmp_path / "kin"
    steps = "200"
    assert main(["run", str(cfg), "--steps", steps, "--quiet", "--out", str(sumo_out)]) == 0
    assert main(["kinematic", "--n", "10", "--steps", steps, "--quiet", "--out", str(kin_out)]) == 0
    a = pd.read_parquet(sumo_out / "trace.parquet")
    b = pd.read_parquet(kin_out / "trace.parquet")
    assert len(a) == len(b) == 200 * 10
    assert (a["step"].to_numpy() == b["step"].to_numpy()).all()
    err = relative_error(a, b)
    assert err.max() < 1e-6, err.max()  # measured: 2.4e-13
    assert err[0] < 1e-12  # the spawn: same draws, exact up to the unit round trip
    # Same schema as the standalone mode, and the other outputs.
    assert pq.read_schema(sumo_out / "trace.parquet").equals(TRACE_SCHEMA)
    s = json.loads((sumo_out / "summary.json").read_text())
    assert s["status"] == "completed" and s["backend"] == "sumo" and s["steps_done"] == 200
    k = json.loads((kin_out / "summary.json").read_text())["config"]
    assert s["config"]["model"] == k["model"] and s["config"]["seed"] == k["seed"]
    assert (sumo_out / "checkpoint-200.npz").exists()
    fcd = pd.read_parquet(sumo_out / "fcd.parquet")  # SUMO's own, SUMO-native
    assert {"vehicle_id", "vehicle_x", "vehicle_y", "vehicle_angle"} <= set(fcd.columns)


def sumo_values(ids, scale) -> tuple:
    """``units.sumo_to_model`` of what libsumo's getters report for ``ids`` now."""
    get = libsumo.vehicle
    front = np.array([get.getPosition(i) for i in ids]).reshape(-1, 2)
    angle, speed, length, width = (
        np.array([f(i) for i in ids], dtype=float)
        for f in (get.getAngle, get.getSpeed, get.getLength, get.getWidth)
    )
    return sumo_to_model(front, angle, speed, length, width, scale)


def test_values_come_from_sumo(tmp_path):
    """What the model sees is what SUMO reports, converted in units.py."""
    run = resolve(load_scenario(small_polygon(tmp_path, n=5)), steps=5)
    backend = SumoBackend(run)
    try:
        c = Coupling(backend, run.config)
        for _ in range(3):
            c.step()
        snap = backend.read()
        ids = list(snap.learners.ids)
        r, v, h, L, W = sumo_values(ids, run.scale)
        assert np.array_equal(snap.learners.r, r) and np.array_equal(snap.learners.v, v)
        assert np.array_equal(snap.learners.heading, h) and np.all(L == 260.0)
        # sizes are read once, at departure: still SUMO's, bit for bit
        assert np.array_equal(snap.learners.length, L) and np.array_equal(snap.learners.width, W)
        # SUMO moves nobody: a vehicle moved by hand is read where it was put.
        libsumo.vehicle.moveToXY(ids[0], "", -1, 50.0, 60.0, 90.0, keepRoute=2)
        libsumo.vehicle.setSpeed(ids[0], 0.1)
        backend.advance()
        moved = backend.read().learners
        assert np.allclose(moved.r[0], [(50.0 - 2.6) / 0.02, 3000.0])
        assert np.allclose(moved.v[0], [0.5, 0.0])
    finally:
        backend.close()


def hold_all_but(backend, k: int) -> list[str]:
    """Write every learner but the k-th where it is (as the loop writes them); their ids."""
    lr = backend.read().learners
    keep = np.arange(len(lr)) != k
    backend.write(lr.ids[keep], lr.r[keep], lr.v[keep], lr.heading[keep])
    return list(lr.ids)


@pytest.mark.parametrize("how", ["removed", "not moved"])
def test_a_learner_sumo_drops_or_hides_leaves_the_snapshot(tmp_path, how):
    """A learner that SUMO no longer knows (removed without the bridge, by someone's call
    between steps, so not among the step's arrived; SUMO's own handling: test_lost.py)
    or no longer shows (off-road and not moved for a step: its getters answer
    INVALID_DOUBLE_VALUE) leaves the next snapshot, never read at -2^30 m, and is recorded
    as vanished; the others keep SUMO's values and sizes, and the loop goes on."""
    run = resolve(load_scenario(small_polygon(tmp_path, n=5)), steps=5)
    backend = SumoBackend(run)
    try:
        c = Coupling(backend, run.config)
        c.step()
        ids = hold_all_but(backend, 1)
        if how == "removed":
            libsumo.vehicle.remove(ids[1])
        backend.advance()
        if how == "not moved":
            assert libsumo.vehicle.getPosition(ids[1])[0] == libsumo.INVALID_DOUBLE_VALUE
        lr = backend.read().learners
        assert list(lr.ids) == ids[:1] + ids[2:]
        # not lost silently: recorded, with no SUMO teleport or removal behind it
        (event,) = backend.new_losses()
        assert event["id"] == ids[1] and event["kind"] == "vanished"
        r, v, h, L, _ = sumo_values(lr.ids, run.scale)
        assert np.array_equal(lr.r, r) and np.array_equal(lr.v, v)
        assert np.array_equal(lr.heading, h) and np.array_equal(lr.length, L)
        c.step()
        assert list(backend.read().learners.ids) == ids[:1] + ids[2:]
    finally:
        backend.close()


def test_initial_vehicles_are_at_rest_at_their_spawn(tmp_path):
    run = resolve(load_scenario(small_polygon(tmp_path, n=8)), steps=1)
    backend = SumoBackend(run)
    try:
        c = Coupling(backend, run.config)
        snap = backend.read()
        assert list(snap.learners.ids) == [str(i) for i in range(8)] and not snap.pending
        assert np.all(snap.learners.v == 0)
        assert np.all((snap.learners.r > 0) & (snap.learners.r < 5000))
        assert np.allclose(snap.learners.r, c.backend.read().learners.r)  # read is pure
    finally:
        backend.close()


# -- mixed traffic ---------------------------------------------------------------------


def test_cars_are_sensed_and_collisions_with_them_counted_apart(tmp_path):
    cfg = copy_scenario(tmp_path, "crossing")
    # A strip along the road, so that the learners spawn among the cars.
    edit(
        cfg.parent / "crossing.add.xml",
        'shape="0,0 100,0 100,100 0,100"',
        'shape="0,45 100,45 100,52 0,52"',
    )
    # A pedestrian on the road: persons are sensed too.
    edit(
        cfg.parent / "crossing.rou.xml",
        '    <flow id="east"',
        '    <person id="walker" depart="0" departPos="60"><walk edges="road_east"/></person>\n'
        '    <flow id="east"',
    )
    run = resolve(load_scenario(cfg), ["spawn_clearance=0"], steps=40)
    c, records = coupled_steps(run, 40)
    s = records[0].sensed
    cars = {f"car_{d}.{i}" for d in ("east", "west") for i in range(5)}
    assert set(s.ids) == cars | {"person:walker"}  # persons named apart from vehicles
    east = [k for k, i in enumerate(s.ids) if i.startswith("car_east")]
    assert np.allclose(s.heading[east], [1.0, 0.0], atol=1e-12)
    assert np.all(s.v[east, 0] > 0)
    is_car = np.isin(s.ids.astype(str), list(cars))
    assert np.all(s.length[is_car] == 260.0) and np.all(s.width[is_car] == 140.0)
    walker = list(s.ids).index("person:walker")
    assert np.isclose(s.length[walker], 0.215 / 0.02)  # SUMO's default pedestrian
    # The cars enter the beta sums of phi1 (MODEL.md).
    rec = records[0]
    bodies = np.concatenate((rec.r, s.r))
    d = np.hypot(*(rec.r[:, None] - bodies[None]).transpose(2, 0, 1))
    np.fill_diagonal(d[:, : len(rec.r)], np.inf)
    phi1 = 1e6 * (1.0 / np.maximum(d, 1e-3) ** 3).sum(1)
    assert np.allclose(rec.inputs[:, 0], phi1, rtol=1e-9)
    m = c.metrics.summary()
    assert m["sensed_collision_events"] > 0  # learners spawned onto the cars
    assert m["collision_events"] + m["sensed_collision_events"] > 0
    assert m["sensed_collision_events"] == c.metrics.collisions.sensed_events
    assert (
        m["vehicle_collision_events"] + m["person_collision_events"]
        == (m["sensed_collision_events"])
    )


def test_a_car_sumo_hides_is_not_sensed_until_it_shows_again(tmp_path):
    """SUMO answers INVALID_DOUBLE_VALUE for a car it hides (here: moved off-road and
    then left alone; a teleporting car is off the road too): it is left out of the
    snapshot (not sensed at -2^30 m), and back once shown. A car someone else removes
    between steps (not among the step's arrivals) is dropped."""
    run = resolve(load_scenario(copy_scenario(tmp_path, "crossing")), ["sense=all"], steps=20)
    backend = SumoBackend(run)
    try:
        c = Coupling(backend, run.config)
        for _ in range(3):
            c.step()
        sensed = list(backend.read().sensed.ids)
        car = next(i for i in sensed if i.startswith("car_"))
        libsumo.vehicle.moveToXY(car, "", -1, -500.0, -500.0, 0.0, keepRoute=2)
        c.step()  # it is off-road now, where it was put
        assert car in backend.read().sensed.ids
        c.step()  # not moved since: hidden
        assert libsumo.vehicle.getPosition(car)[0] == libsumo.INVALID_DOUBLE_VALUE
        s = backend.read().sensed
        assert list(s.ids) == [i for i in sensed if i != car]
        assert np.abs(s.r).max() < 1e6
        libsumo.vehicle.moveToXY(car, "", -1, 10.0, 10.0, 90.0, keepRoute=2)
        c.step()
        s = backend.read().sensed
        k = list(s.ids).index(car)
        assert np.allclose(s.r[k], [(10.0 - 2.6) / 0.02, 10.0 / 0.02])
        gone = next(i for i in s.ids if i.startswith("car_") and i != car)
        libsumo.vehicle.remove(gone)
        c.step()  # (and `car`, left alone again, is hidden again)
        assert set(backend.read().sensed.ids) == set(s.ids) - {gone, car}
    finally:
        backend.close()


# -- flows -----------------------------------------------------------------------------


def test_learners_join_and_leave_mid_run(tmp_path):
    cfg = copy_scenario(tmp_path)
    write_routes(
        cfg,
        learners_xml(3)
        + """
    <flow id="late" type="autonomous" route="depot" begin="1" period="0.5" number="4"
          departSpeed="0" departPos="free">
        <param key="bridge.stay" value="2"/>
    </flow>""",
    )
    run = resolve(load_scenario(cfg), steps=80)
    c, records = coupled_steps(run, 80)
    first, last = {}, {}
    for rec in records:
        for k, i in enumerate(rec.ids):
            if i not in first:
                first[i] = (rec.step, rec.v[k].copy(), rec.r[k].copy())
            last[i] = rec.step
    late = [f"late.{k}" for k in range(4)]
    assert set(first) == {"0", "1", "2", *late}
    for k, i in enumerate(late):
        step, v, r = first[i]
        # Step j reads SUMO's time 0.2 + j/10 s (one step departs the initial learners,
        # one makes them visible); departing at 1 + k/2 s, it is pending at 1.1 + k/2 s
        # and at its spawn from the next step.
        assert step == 10 + 5 * k
        assert np.all(v == 0) and np.all((r >= 0) & (r <= 5000))
        assert last[i] - step == 20  # 2 s after its first step it leaves
    assert all(last[i] == 79 for i in "012")
    assert c.population.alive.sum() == 3  # the slots of the leavers are free
    assert len(c.population.ids) <= 8


def burst_run_entries() -> int:
    """numba's cache entries of :func:`bridge.model.burst.run` (NUMBA_CACHE_DIR, else
    beside its source)."""
    import bridge.model.burst as burst

    where = os.environ.get("NUMBA_CACHE_DIR") or Path(burst.__file__).parent / "__pycache__"
    return len(list(Path(where).rglob("burst.run-*.nbc")))


def test_1000_vehicles_depart_and_move_without_crash(tmp_path):
    """The crash pattern of bridge/sumo/SUMO.md (FCD on, many vehicles moved at once) in a
    subprocess, so that a segfault fails this test instead of the whole session.

    1000 learners run the kernel's parallel step: libgomp, when it loads, must find the
    passive wait policy that bridge.cli sets (spin count 0; libgomp's own default, with
    the policy unset, spins 300 000 times after each parallel region)."""
    cfg = copy_scenario(tmp_path)
    edit(
        cfg.parent / "polygon.add.xml",
        'shape="0,0 100,0 100,100 0,100"',
        'shape="0,0 1000,0 1000,1000 0,1000"',
    )
    write_routes(cfg, learners_xml(1000))
    out = tmp_path / "out"
    cached = burst_run_entries()
    env = {k: v for k, v in os.environ.items() if not k.startswith(("OMP_", "GOMP_"))}
    env["OMP_DISPLAY_ENV"] = "verbose"  # libgomp prints its settings as it loads
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "bridge",
            "run",
            str(cfg),
            "--steps",
            "3",
            "--quiet",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
        env=env,
    )
    assert p.returncode == 0, p.stderr[-2000:]
    assert "GOMP_SPINCOUNT = '0'" in p.stderr, p.stderr[-2000:]
    # the learners alone: the JIT burst with the threaded kernel, which numba keys by the
    # kernel's dispatcher object; cached, each process added an entry no other reused,
    # until saving one failed ("underlying object has vanished") and the run died
    assert burst_run_entries() == cached
    t = pd.read_parquet(out / "trace.parquet")
    assert len(t) == 3000 and t["id"].nunique() == 1000
    fcd = pd.read_parquet(out / "fcd.parquet")
    assert fcd["vehicle_id"].nunique() == 1000


# -- the command -----------------------------------------------------------------------


def test_help():
    p = subprocess.run(
        [sys.executable, "-m", "bridge", "run", "--help"],
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
    )
    assert "CFG" in p.stdout and "--set KEY=VALUE" in p.stdout and "--trace-every" in p.stdout


def test_trace_every_sets_the_fcd_period(tmp_path):
    cfg = small_polygon(tmp_path, n=3)
    out = tmp_path / "out"
    assert (
        main(
            [
                "run",
                str(cfg),
                "--steps",
                "20",
                "--trace-every",
                "5",
                "--quiet",
                "--checkpoint-every",
                "10",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert sorted(p.name for p in out.glob("checkpoint-*.npz")) == [
        "checkpoint-10.npz",
        "checkpoint-20.npz",
    ]
    assert sorted(pd.read_parquet(out / "trace.parquet")["step"].unique()) == [0, 5, 10, 15]
    times = np.unique(pd.read_parquet(out / "fcd.parquet")["timestep_time"].to_numpy())
    assert np.allclose(np.diff(times), 0.5)


def test_seed_and_sumo_options_pass_through(tmp_path):
    cfg = small_polygon(tmp_path, n=3)
    a, b = tmp_path / "a", tmp_path / "b"
    assert (
        main(
            [
                "run",
                str(cfg),
                "--steps",
                "5",
                "--seed",
                "3",
                "--quiet",
                "--out",
                str(a),
                "--",
                "--step-log.period",
                "1000",
            ]
        )
        == 0
    )
    assert main(["run", str(cfg), "--steps", "5", "--quiet", "--out", str(b)]) == 0
    sa = json.loads((a / "summary.json").read_text())
    assert sa["seed"] == 3 and sa["sumo_args"] == ["--step-log.period", "1000"]
    assert json.loads((b / "summary.json").read_text())["seed"] == 0  # the sumocfg's
    ta, tb = pd.read_parquet(a / "trace.parquet"), pd.read_parquet(b / "trace.parquet")
    assert not np.allclose(ta["x"], tb["x"])


def test_an_unknown_sumo_option_is_a_usage_error(tmp_path, capsys):
    out = tmp_path / "out"
    code = main(
        [
            "run",
            str(small_polygon(tmp_path, 2)),
            "--steps",
            "2",
            "--quiet",
            "--out",
            str(out),
            "--",
            "--no-such-option",
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) >= 1
    assert "SUMO refused" in err[-1] and not out.exists()


def test_a_sumo_error_mid_run_keeps_what_was_written(tmp_path, capsys, monkeypatch):
    cfg = small_polygon(tmp_path, n=4)
    real = libsumo.simulationStep
    calls = {"n": 0}

    def failing_step(*args):
        calls["n"] += 1
        if calls["n"] > 12:
            raise libsumo.TraCIException("boom")
        return real(*args)

    monkeypatch.setattr(libsumo, "simulationStep", failing_step)
    out = tmp_path / "out"
    code = main(["run", str(cfg), "--steps", "50", "--quiet", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and "SUMO failed while simulationStep: boom" in err[-1]
    t = pd.read_parquet(out / "trace.parquet")  # published, with the steps done
    assert 5 <= t["step"].max() < 50
    assert len(pd.read_parquet(out / "fcd.parquet"))  # SUMO was closed cleanly
    # and the summary says so, with the metrics of the steps done
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "error"
    assert summary["message"] == "SUMO failed while simulationStep: boom"
    # the failing step computed and recorded its model step, then SUMO failed to advance:
    # the metrics cover every step the trace holds; steps_done counts the completed ones
    assert summary["steps_done"] == t["step"].max()
    assert summary["metrics"]["particle_steps"] == len(t) == 4 * (summary["steps_done"] + 1)
    monkeypatch.undo()
    assert main(["run", str(cfg), "--steps", "2", "--quiet", "--out", str(tmp_path / "o2")]) == 0


SNAPPED = pytest.mark.xfail(
    strict=True,
    reason=(
        "learners 32 and 36 spawn ~6 m from the road at y = 50 m and SUMO's moveToXY "
        "(keepRoute=2) reads them back off the model's motion (v = 0 at step 1, 0.26 off)"
    ),
)


@pytest.mark.parametrize("name", ["polygon", pytest.param("crossing", marks=SNAPPED), "plaza"])
def test_every_scenario_runs_the_model(tmp_path, name):
    """Six steps of each scenario: every learner, every step, moves as MODEL.md says."""
    out = tmp_path / name
    cfg = ROOT / "scenarios" / f"{name}.sumocfg"
    assert main(["run", str(cfg), "--steps", "6", "--quiet", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "completed" and s["steps_done"] == 6
    assert int(np.load(out / "checkpoint-6.npz")["step"]) == 6
    t = pd.read_parquet(out / "trace.parquet").sort_values(["id", "step"])
    assert sorted(t["step"].unique()) == list(range(6))
    assert t.groupby("step")["id"].nunique().min() == s["config"]["world"]["n"]
    # r(t + eps) = r(t) + eps/2 (v(t) + v(t + eps)), read back from SUMO (eps = 1)
    nxt = t.groupby("id")[["step", "x", "y", "vx", "vy"]].shift(-1)
    pair = (nxt["step"] == t["step"] + 1).to_numpy()
    assert pair.sum() >= 5 * s["config"]["world"]["n"]
    moved = t[["x", "y"]].to_numpy() + 0.5 * (
        t[["vx", "vy"]].to_numpy() + nxt[["vx", "vy"]].to_numpy()
    )
    np.testing.assert_allclose(moved[pair], nxt[["x", "y"]].to_numpy()[pair], atol=1e-9)
    # spawned at rest; then the network's speed, in [0.5, sigma(sqrt 2)] v_max
    first = t.groupby("id")["step"].transform("min") == t["step"]
    speed = np.hypot(t["vx"], t["vy"])
    assert (speed[first] == 0).all()
    assert speed[~first].between(0.5, 1 / (1 + np.exp(-np.sqrt(2)))).all()
    np.testing.assert_allclose(t["phi4"], speed, atol=1e-12)
    np.testing.assert_allclose(t["H"], t["H0"] + t["H1"] + t["H2"], atol=1e-12)


# -- resume ----------------------------------------------------------------------------


def test_resume_continues_the_run(tmp_path):
    """A SUMO run resumed from its checkpoint follows the unbroken run.

    SUMO restarts from the scenario and is stepped on to the checkpoint's time; the
    learners are put back at their read-back state, so the first resumed step differs by
    at most the unit round trip (~1e-16), which 10 cars do not amplify.
    """
    cfg = small_polygon(tmp_path, n=10)
    full, part = tmp_path / "full", tmp_path / "part"
    assert main(["run", str(cfg), "--steps", "60", "--quiet", "--out", str(full)]) == 0
    assert main(["run", str(cfg), "--steps", "30", "--quiet", "--out", str(part)]) == 0
    assert (
        main(
            [
                "run",
                str(cfg),
                "--resume",
                str(part / "checkpoint-30.npz"),
                "--steps",
                "60",
                "--quiet",
            ]
        )
        == 0
    )
    a = pd.read_parquet(part / "trace.parquet")
    b = pd.read_parquet(full / "trace.parquet")
    assert len(a) == len(b) == 60 * 10
    assert (a["step"].to_numpy() == b["step"].to_numpy()).all()
    assert relative_error(a, b).max() < 1e-9
    for col in ("phi1", "H"):
        assert np.allclose(a[col], b[col], rtol=1e-9, atol=1e-12)
    s = json.loads((part / "summary.json").read_text())
    assert s["status"] == "completed" and s["steps_done"] == 60
    fa, fb = pd.read_parquet(part / "fcd.parquet"), pd.read_parquet(full / "fcd.parquet")
    assert sorted(set(fa.timestep_time)) == sorted(set(fb.timestep_time))
    assert len(fa) == len(fb) and not list(part.glob("fcd.before-resume*"))


def test_a_sumo_resume_records_as_its_run_did(tmp_path):
    """``bridge run --resume`` with no output flags keeps the checkpoint's run's trace and
    FCD every 4 steps and its checkpoints every 30, as the unbroken run has them."""
    cfg = small_polygon(tmp_path, n=6)
    full, part = tmp_path / "full", tmp_path / "part"
    cadence = ["--trace-every", "4", "--checkpoint-every", "30", "--keep-checkpoints", "0"]
    for d, n in ((full, "90"), (part, "60")):
        assert main(["run", str(cfg), "--steps", n, *cadence, "--quiet", "--out", str(d)]) == 0
    resume = ["--resume", str(part / "checkpoint-60.npz"), "--steps", "90", "--quiet"]
    assert main(["run", str(cfg), *resume]) == 0
    a, b = (pd.read_parquet(d / "trace.parquet") for d in (part, full))
    assert list(a["step"]) == list(b["step"]) and set(a["step"]) == set(range(0, 90, 4))
    fa, fb = (pd.read_parquet(d / "fcd.parquet") for d in (part, full))
    assert sorted(set(fa.timestep_time)) == sorted(set(fb.timestep_time))
    names = [sorted(p.name for p in d.glob("checkpoint-*")) for d in (part, full)]
    assert names[0] == names[1] == ["checkpoint-30.npz", "checkpoint-60.npz", "checkpoint-90.npz"]


def test_a_resume_past_time_to_teleport_loses_no_learner(tmp_path):
    """SUMO replays a resumed run up to its checkpoint with the learners waiting on the
    depot, where at steps of 0.5 s or more they stand (IDM at 0.2 m/s does not set off);
    with ``--time-to-teleport 10`` and 30 s to replay, SUMO would teleport the front one
    for waiting (a loss the unbroken run never had, or a resume refused as "not in this
    scenario" when it is still gone at the checkpoint's time). On the depot a learner
    wears its twin vType, which SUMO never teleports for waiting: the resumed run
    reports what the unbroken one does, no loss, and follows it."""
    cfg = small_polygon(tmp_path, n=10)
    edit(cfg, '<step-length value="0.1"/>', '<step-length value="1"/>')
    full, part = tmp_path / "full", tmp_path / "part"
    sumo = ["--", "--time-to-teleport", "10"]
    assert main(["run", str(cfg), "--steps", "40", "--quiet", "--out", str(full), *sumo]) == 0
    assert main(["run", str(cfg), "--steps", "30", "--quiet", "--out", str(part), *sumo]) == 0
    resume = ["--resume", str(part / "checkpoint-30.npz"), "--steps", "40", "--quiet"]
    assert main(["run", str(cfg), *resume, *sumo]) == 0
    s_full, s_part = (json.loads((d / "summary.json").read_text()) for d in (full, part))
    assert s_full["learner_losses"] == [] and s_part["learner_losses"] == []
    assert s_part["learners_at_end"] == s_full["learners_at_end"] == 10
    a, b = (pd.read_parquet(d / "trace.parquet") for d in (part, full))
    assert len(a) == len(b) == 40 * 10 and relative_error(a, b).max() < 1e-9


def test_resume_with_flows_keeps_who_is_there(tmp_path):
    """Visitors join and leave the plaza; a resumed run has the same cars at every step."""
    cfg = ROOT / "scenarios" / "plaza.sumocfg"
    full, part = tmp_path / "full", tmp_path / "part"
    assert main(["run", str(cfg), "--steps", "1100", "--quiet", "--out", str(full)]) == 0
    assert (
        main(
            [
                "run",
                str(cfg),
                "--steps",
                "1020",
                "--checkpoint-every",
                "1000",
                "--quiet",
                "--out",
                str(part),
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "run",
                str(cfg),
                "--resume",
                str(part / "checkpoint-1000.npz"),
                "--steps",
                "1100",
                "--quiet",
            ]
        )
        == 0
    )
    a = pd.read_parquet(part / "trace.parquet")
    b = pd.read_parquet(full / "trace.parquet")
    ids_a = a.groupby("step").id.apply(lambda s: sorted(s))
    ids_b = b.groupby("step").id.apply(lambda s: sorted(s))
    assert ids_a.equals(ids_b)
    left = set(b[b.step < 1000].id) - set(b[b.step == 1000].id)
    assert left  # some visitors had left before the checkpoint
    err = relative_error(a, b)
    assert err[:1000].max() == 0.0  # the rows before the checkpoint are kept as they were
    # the resumed state is the read-back state to the unit round trip (measured 7e-15);
    # 30+ interacting cars then amplify it tenfold every ~10 steps (the model, not SUMO)
    assert err[1000] < 1e-12 and err[1000:1010].max() < 1e-10


def test_vehicles_that_never_departed_are_listed(tmp_path, capsys):
    """A car whose departure slot is taken (car_east.0 departs at the same place and
    time, and at 0.4 m/s frees it only after ~19 s) cannot be inserted within 1 s. (It
    comes after the other cars of t = 0: SUMO inserts an edge's vehicles in order, so it
    would hold back those behind it too.)"""
    cfg = copy_scenario(tmp_path, "crossing")
    last = (
        '<vehicle id="car_west.4" type="car" route="westward" depart="0" departPos="190" '
        'departSpeed="max"/>'
    )
    edit(
        cfg.parent / "crossing.rou.xml",
        last,
        last + '\n    <vehicle id="blocked" type="car" route="eastward" depart="0" '
        'departPos="10" departSpeed="max"/>',
    )
    out = tmp_path / "out"
    assert main(["run", str(cfg), "--steps", "10", "--out", str(out)]) == 0
    screen = capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["never_departed"] == ["blocked"]
    assert re.search(r"never departed\s+blocked", screen), screen
    assert summary["sensed"] == {"vehicles": 10, "persons": 0}  # the ten cars of t = 0
    assert re.search(r"sensed SUMO vehicles / persons\s+10 / 0", screen), screen


@pytest.mark.parametrize("radius, learners_only", [("0", True), ("all", False)])
def test_the_fcd_holds_the_learners_and_the_bodies_near_them(tmp_path, radius, learners_only):
    """``--fcd-radius 0``: only the learners (the SUMO cars of ``mixed`` drive on a road
    beside the area, farther than 0 m from every learner); ``all``: SUMO's cars too. The
    first frame is the learners' spawns (step 0), not their departure onto the depot."""
    out = tmp_path / radius
    cfg = str(ROOT / "scenarios" / "mixed.sumocfg")
    assert (
        main(["run", cfg, "--steps", "20", "--quiet", "--fcd-radius", radius, "--out", str(out)])
        == 0
    )
    fcd = pd.read_parquet(out / "fcd.parquet")
    trace = pq.read_table(out / "trace.parquet").to_pandas()
    learners = set(trace["id"])
    assert learners <= set(fcd["vehicle_id"])
    assert (set(fcd["vehicle_id"]) == learners) is learners_only
    first = fcd[fcd["timestep_time"] == fcd["timestep_time"].min()]
    first = first[first["vehicle_id"].isin(learners)]
    area = np.array(load_scenario(cfg).polygon_m)  # (the depot lies 1 km below the net)
    assert len(first) == len(learners)
    assert (first["vehicle_y"] > area[:, 1].min() - 10.0).all()  # (front bumpers: + 5.2 m)
    assert sorted(fcd["timestep_time"].unique())[:2] == [0.1, 0.2]  # (0.0: the depot)


def test_sumo_s_own_messages_at_start_are_one_line_when_it_refuses_and_kept_when_not(
    tmp_path, capfd
):
    """SUMO writes to the process's stderr itself: refusing an unknown option it printed
    its own lines before the bridge's one. Held while SUMO starts, they are now the one
    line's (exit 2, nothing written); a start that succeeds passes them on unchanged."""
    out, cfg = tmp_path / "out", "scenarios/crossing.sumocfg"
    capfd.readouterr()
    code = main(["run", cfg, "--steps", "2", "--quiet", "--out", str(out), "--", "--meso", "1"])
    err = capfd.readouterr().err.strip().splitlines()
    assert code == 2 and not out.exists()
    assert len(err) == 1 and err[0].startswith("bridge run: error: SUMO refused"), err
    assert "No option with the name 'meso' exists" in err[0], err
    warned = ["--no-warnings", "false", "--save-state.times", "99999"]
    assert main(["run", cfg, "--steps", "2", "--quiet", "--out", str(out), "--", *warned]) == 0
    err = capfd.readouterr().err
    assert "Warning: The save-state time=99999 will not be used before simulation end" in err
