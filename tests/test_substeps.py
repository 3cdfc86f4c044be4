"""Sub-steps (issue 29): K model steps per SUMO step (bridge/sim/substeps.py).

The expectations are computed apart from the code under test: the standalone world from
its own configuration written here (the scale 0.2 m/s x 0.1 s / K by hand), SUMO's
bodies from libsumo's own getters at the SUMO steps, the automatic K from exact
fractions.
"""

import json
import math
from fractions import Fraction
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from test_sumo import copy_scenario, edit, learners_xml, libsumo, small_polygon

from bridge.cli import main
from bridge.core.config import ModelConfig, RunConfig, WorldConfig
from bridge.core.units import sumo_to_model
from bridge.experiments.equivalence import relative_error
from bridge.experiments.runs import substep_backend
from bridge.sim import substeps
from bridge.sim.coupling import Coupling
from bridge.sim.standalone import kinematic_world
from bridge.sim.substeps import auto_substeps
from bridge.sumo.backend import SumoBackend
from bridge.sumo.scenario import load_scenario, resolve

ROOT = Path(__file__).resolve().parents[1]
ROAD_SPEEDS = ROOT / "scenarios" / "road-speeds.sumocfg"


def records_frame(records) -> pd.DataFrame:
    """The trace's ``step, id, x, y, vx, vy`` of coupling records."""
    rows = [
        (rec.step, i, *r, *v)
        for rec in records
        for i, r, v in zip(rec.ids.tolist(), rec.r.tolist(), rec.v.tolist(), strict=True)
    ]
    return pd.DataFrame(rows, columns=["step", "id", "x", "y", "vx", "vy"])


def test_k_substeps_equal_the_standalone_world_of_k_times_the_steps(tmp_path):
    """No SUMO traffic: 4 learners, K = 3, 15 SUMO steps = 45 model steps, against the
    standalone world of the same layout (the polygon and car in units of 0.02 m / 3)."""
    k, n, sumo_steps = 3, 4, 15
    cfg = small_polygon(tmp_path, n=n)
    out = tmp_path / "sumo"
    sets = ["--set", f"substeps={k}", "--set", "trace_substeps=on"]
    argv = ["run", str(cfg), "--steps", str(sumo_steps), "--quiet", "--out", str(out), *sets]
    assert main(argv) == 0
    a = pd.read_parquet(out / "trace.parquet")
    unit = 0.2 * 0.1 / k  # m per model unit
    world = WorldConfig(
        n=n,
        polygon=((0, 0), (100 / unit, 0), (100 / unit, 100 / unit), (0, 100 / unit)),
        car_length=5.2 / unit,
        car_width=2.8 / unit,
        arrival_radius=130.0,
    )
    sim = kinematic_world(RunConfig(model=ModelConfig(), world=world, steps=k * sumo_steps))
    b = records_frame([sim.step() for _ in range(k * sumo_steps)])
    assert len(a) == len(b) == n * k * sumo_steps  # every model step traced
    err = relative_error(a, b)
    assert len(err) == k * sumo_steps
    assert err.max() <= 1e-9, err.max()  # measured: 1e-14
    s = json.loads((out / "summary.json").read_text())
    assert s["steps_done"] == k * sumo_steps and s["substeps"] == k
    assert not s["substeps_auto"] and s["model_step_s"] == pytest.approx(0.1 / k)


class LateLearner:
    """Learner "3" enters the standalone world as SUMO departs it at 0.5 s under K = 3:
    on the depot at SUMO step 5, placed at model step 3 x 4 = 12, driving from 13."""

    def __init__(self) -> None:
        self.done = False

    def due(self, step: int) -> list:
        out = [(str(i), None) for i in range(3)] if step == 0 else []
        if step >= 13 and not self.done:
            self.done = True
            out.append(("3", None))
        return out


def test_a_learner_placed_between_sumo_steps_drives_from_the_next_model_step(tmp_path):
    k, sumo_steps = 3, 12
    cfg = small_polygon(tmp_path, n=3)
    rou = cfg.parent / "polygon.rou.xml"
    edit(
        rou,
        "</routes>",
        learners_xml(1, depart=0.5, prefix="3").replace('"30"', '"3"') + "\n</routes>",
    )
    out = tmp_path / "sumo"
    sets = ["--set", f"substeps={k}", "--set", "trace_substeps=on"]
    argv = ["run", str(cfg), "--steps", str(sumo_steps), "--quiet", "--out", str(out), *sets]
    assert main(argv) == 0
    a = pd.read_parquet(out / "trace.parquet")
    assert a[a["id"] == "3"]["step"].min() == 13
    unit = 0.2 * 0.1 / k
    world = WorldConfig(
        n=4,
        polygon=((0, 0), (100 / unit, 0), (100 / unit, 100 / unit), (0, 100 / unit)),
        car_length=5.2 / unit,
        car_width=2.8 / unit,
        arrival_radius=130.0,
    )
    config = RunConfig(model=ModelConfig(), world=world, steps=k * sumo_steps)
    sim = kinematic_world(config, departures=LateLearner())
    b = records_frame([sim.step() for _ in range(k * sumo_steps)])
    assert len(a) == len(b)
    err = relative_error(a, b)
    assert err.max() <= 1e-9, err.max()


def test_the_trace_is_per_sumo_step_by_default(tmp_path):
    cfg = small_polygon(tmp_path, n=2)
    out = tmp_path / "sumo"
    argv = ["run", str(cfg), "--steps", "6", "--quiet", "--out", str(out), "--set", "substeps=4"]
    assert main(argv) == 0
    steps = sorted(set(pd.read_parquet(out / "trace.parquet")["step"]))
    assert steps == [0, 4, 8, 12, 16, 20]
    fcd = pd.read_parquet(out / "fcd.parquet")
    times = np.unique(fcd["timestep_time"].to_numpy())
    assert np.allclose(np.diff(times), 0.1)  # SUMO's FCD: every SUMO step


def traffic_scenario(tmp_path, learners: int = 3) -> Path:
    """The crossing scenario (cars on a road through the area) with a few learners."""
    cfg = copy_scenario(tmp_path, "crossing")
    rou = cfg.parent / "crossing.rou.xml"
    lines = [ln for ln in rou.read_text().splitlines() if 'type="autonomous"' not in ln]
    end = next(k for k, ln in enumerate(lines) if "<flow" in ln or "</routes>" in ln)
    rou.write_text("\n".join([*lines[:end], learners_xml(learners), *lines[end:]]) + "\n")
    return cfg


def test_sensed_bodies_move_with_their_velocity_between_sumo_steps(tmp_path):
    """At sub-step k the sensed SUMO cars are at r + k eps v of the SUMO step, r and v
    from libsumo's getters then; SUMO steps exactly once every K model steps."""
    k = 4
    run = resolve(load_scenario(traffic_scenario(tmp_path)), [f"substeps={k}"], steps=5)
    host = SumoBackend(run)
    backend = substep_backend(host, run)
    c = None
    try:
        c = Coupling(backend, run.config)
        t0 = libsumo.simulation.getTime()
        checked = 0
        for step in range(5 * k):
            if step % k == 0:
                ids = [i for i in libsumo.vehicle.getIDList() if i.startswith("car_")]
                expected = sumo_cars(ids, run.scale)
            rec = c.step()
            got = dict(zip(rec.sensed.ids.tolist(), rec.sensed.r.tolist(), strict=True))
            if step % k == 0:
                sensed = set(got)  # (those within the sensing reach)
            assert set(got) == sensed
            for i, r0, v0 in zip(ids, *expected, strict=True):
                if i not in sensed:
                    continue
                want = np.asarray(r0) + (step % k) * run.config.model.eps * np.asarray(v0)
                assert np.allclose(got[i], want, rtol=0, atol=1e-9), (step, i)
                checked += (step % k) > 0 and np.any(v0)
            sumo_steps = (step + 1) // k
            assert libsumo.simulation.getTime() == pytest.approx(t0 + 0.1 * sumo_steps)
        assert checked > 10
    finally:
        (c or backend).close()


def sumo_cars(ids, scale) -> tuple:
    """``(r, v)`` model units of SUMO's vehicles ``ids``, from libsumo's getters now."""
    get = libsumo.vehicle
    front = np.array([get.getPosition(i) for i in ids]).reshape(-1, 2)
    angle, speed, length, width = (
        np.array([f(i) for i in ids], dtype=float)
        for f in (get.getAngle, get.getSpeed, get.getLength, get.getWidth)
    )
    r, v, *_ = sumo_to_model(front, angle, speed, length, width, scale)
    return r, v


def test_one_substep_is_the_sumo_backend_bit_for_bit(tmp_path):
    run = resolve(load_scenario(traffic_scenario(tmp_path)), [], steps=30)

    def steps(wrap):
        host = SumoBackend(run)
        backend = substep_backend(host, run) if wrap else host
        c = None
        try:
            c = Coupling(backend, run.config)
            return [c.step() for _ in range(30)]
        finally:
            (c or backend).close()

    plain, wrapped = steps(False), steps(True)
    for a, b in zip(plain, wrapped, strict=True):
        for field in ("r", "v", "heading", "loss", "r_next", "v_next"):
            assert np.array_equal(getattr(a, field), getattr(b, field)), field
        assert np.array_equal(a.sensed.r, b.sensed.r)


def test_auto_substeps_keep_the_papers_distance_per_step():
    def exact(v, dt, length):
        return max(1, math.ceil(Fraction(v) * Fraction(dt) * 260 / Fraction(length)))

    # 0.2 x 0.1 x 260 / 5.2 is 1.0000000000000002 in binary floating point: K is 1
    for case in [("0.2", "0.1", "5.2"), ("10", "0.1", "5"), ("13.89", "0.1", "4.5"),
                 ("8", "1", "5"), ("0.05", "0.1", "5.2"), ("9.7", "0.25", "4.3")]:  # fmt: skip
        assert auto_substeps(*map(float, case)) == exact(*case), case
    run = resolve(load_scenario(ROAD_SPEEDS))
    assert (run.substeps, run.substeps_auto) == (78, True)
    assert run.scale.metres == pytest.approx(15 * 0.1 / 78, rel=1e-15)
    assert run.config.world.car_length == pytest.approx(260.0, rel=1e-12)
    assert not [w for w in run.warnings if "car lengths per model step" in w]


def test_the_regime_warning_speaks_of_model_steps(tmp_path):
    cfg = small_polygon(tmp_path, n=2)
    edit(cfg.parent / "polygon.add.xml", 'maxSpeed="0.2"', 'maxSpeed="10"')
    (note,) = [w for w in resolve(load_scenario(cfg)).warnings if "the learners' car" in w]
    assert "car lengths per model step" in note and "substeps=auto (50 model steps" in note
    assert not [w for w in resolve(load_scenario(cfg), ["substeps=auto"]).warnings if "car" in w]


@pytest.mark.parametrize("value", ["0", "-1", "x", "2.5"])
def test_bad_substeps_are_one_line(tmp_path, capsys, value):
    cfg = small_polygon(tmp_path, n=2)
    argv = ["run", str(cfg), "--steps", "2", "--out", str(tmp_path / "o")]
    assert main([*argv, "--set", f"substeps={value}"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "substeps" in err and "integer >= 1" in err, err
    text = (cfg.parent / "polygon.add.xml").read_text()
    param = f'<param key="bridge.substeps" value="{value}"/>\n        <param key="bridge.eta"'
    (cfg.parent / "polygon.add.xml").write_text(text.replace('<param key="bridge.eta"', param))
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "bridge.substeps" in err, err
    assert not (tmp_path / "o").exists()


def test_a_checkpoint_between_sumo_steps_resumes(tmp_path):
    """An interrupt may checkpoint at sub-step k: the resumed run goes on from there and
    follows the unbroken run to the unit round trip."""
    k, steps = 3, 10
    cfg = small_polygon(tmp_path, n=4)
    sets = ["--set", f"substeps={k}", "--set", "trace_substeps=on"]
    whole = tmp_path / "whole"
    assert (
        main(["run", str(cfg), "--steps", str(steps), "--quiet", "--out", str(whole), *sets]) == 0
    )
    run = resolve(load_scenario(cfg), [f"substeps={k}", "trace_substeps=on"], steps=steps)
    broken = tmp_path / "broken"
    broken.mkdir()
    backend = substep_backend(SumoBackend(run), run)
    c = Coupling(backend, run.config)
    try:
        for _ in range(3 * k + 2):
            c.step()
        assert backend.substep == 2  # (past half a SUMO step: not SUMO's nearest step)
        c.checkpoint(broken / "checkpoint-11.npz")
    finally:
        c.close()
    argv = ["run", str(cfg), "--resume", str(broken / "checkpoint-11.npz"), "--steps", str(steps)]
    assert main([*argv, "--quiet"]) == 0
    a = pd.read_parquet(broken / "trace.parquet")
    b = pd.read_parquet(whole / "trace.parquet")
    b = b[b["step"] >= 11]
    assert sorted(set(a["step"])) == list(range(11, k * steps))
    err = relative_error(a, b)
    assert err.max() <= 1e-9, err.max()
    # SUMO resumed at the checkpoint's SUMO step: its frames are the unbroken run's
    fa, fb = (pd.read_parquet(d / "fcd.parquet") for d in (broken, whole))
    m = fa.merge(fb, on=["timestep_time", "vehicle_id"], suffixes=("_a", "_b"))
    assert len(m) == len(fa) and fa["timestep_time"].max() == fb["timestep_time"].max()
    assert np.allclose(m["vehicle_x_a"], m["vehicle_x_b"], rtol=0, atol=1e-6)


def test_road_speeds_reports_speeds_in_metres_per_second(tmp_path, capsys):
    out = tmp_path / "rs"
    assert main(["run", str(ROAD_SPEEDS), "--steps", "5", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "completed" and s["steps_done"] == 5 * 78
    assert (s["substeps"], s["substeps_auto"], s["step_length_s"]) == (78, True, 0.1)
    speed = s["learner_speed_mps"]
    # the model's speeds lie in [0.5, sigma(sqrt 2)) v_max, v_max = maxSpeed = 15 m/s
    assert 7.5 <= speed["min"] <= speed["mean"] <= speed["max"] < 12.07, speed
    assert speed["learner_steps"] == 8 * 5 * 78
    assert set(s["collision_events_by_kind"]) == {"learner", "vehicle", "person"}
    (row,) = [r for r in capsys.readouterr().out.splitlines() if "learner speed [m/s]" in r]
    mean, low, high = (f"{speed[k]:.2f}" for k in ("mean", "min", "max"))
    assert row.split()[-2:] == [mean, f"({low}-{high})"], row


@pytest.mark.parametrize("n", [1, 7, 8, 9, 17, 130])
def test_speeds_of_several_steps_add_as_those_of_each_in_turn(n):
    """The fast lane hands over a burst's velocities ``[k, n, 2]`` at once: the speeds'
    sum, count, min and max as those of each step's ``[n, 2]`` (numpy's pairwise sum
    of each step's speeds, the steps added in order; n around numpy's blocks of 8)."""
    v = np.random.default_rng(n).normal(size=(11, n, 2)) * 10.0
    total, lo, hi = 0.0, math.inf, -math.inf
    for row in v:  # (one step's record, as the loop's step() writes it)
        speed = np.hypot(row[:, 0], row[:, 1])
        total += float(speed.sum())
        lo, hi = min(lo, float(speed.min())), max(hi, float(speed.max()))
    batch = substeps.SubstepBackend(object(), 2, 0.1)
    batch._record_speeds(v[:4])
    batch._record_speeds(v[4])
    batch._record_speeds(v[5:])
    assert batch._speeds == [total, 11 * n, lo, hi]
