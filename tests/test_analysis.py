"""bridge.analysis.runs: readers against real SUMO output, arrivals from a hand-made trace, and
a small real run end to end (hand-made encounters: test_encounters.py)."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from bridge.analysis import encounters as E
from bridge.analysis import fcd as F
from bridge.analysis import runs as A
from bridge.cli import main
from bridge.core.errors import ConfigError

BIN = Path(sys.executable).parent
NODES = '<nodes><node id="a" x="0" y="0"/><node id="b" x="300" y="100"/></nodes>'
EDGES = '<edges><edge id="ab" from="a" to="b" numLanes="2" speed="13.9"/></edges>'
ROUTES = """<routes>
  <vType id="car" length="4.5" width="1.8" maxSpeed="12"/>
  <vType id="bus" vClass="bus" length="12" width="2.5" maxSpeed="10"/>
  <route id="r" edges="ab"/>
  <vehicle id="v0" type="car" route="r" depart="0" departSpeed="0"/>
  <vehicle id="v1" type="bus" route="r" depart="2" departSpeed="0"/>
  <vehicle id="v2" type="car" route="r" depart="4" departSpeed="0" departLane="1"/>
</routes>
"""


def _tool(name: str) -> str:
    path = BIN / name
    if path.exists():
        return str(path)
    found = shutil.which(name)
    if found is None:
        pytest.skip(f"{name} not installed")
    return found


@pytest.fixture(scope="module")
def sumo_fcd(tmp_path_factory) -> dict[str, Path]:
    """One SUMO run written as FCD XML, XML.gz, CSV and Parquet."""
    d = tmp_path_factory.mktemp("sumo")
    (d / "n.nod.xml").write_text(NODES)
    (d / "n.edg.xml").write_text(EDGES)
    (d / "r.rou.xml").write_text(ROUTES)
    subprocess.run(
        [
            _tool("netconvert"),
            "-n",
            "n.nod.xml",
            "-e",
            "n.edg.xml",
            "-o",
            "n.net.xml",
            "--offset.disable-normalization",
        ],
        cwd=d,
        check=True,
        capture_output=True,
    )
    out = {}
    for name in ("fcd.xml", "fcd.xml.gz", "fcd.csv", "fcd.parquet"):
        subprocess.run(
            [
                _tool("sumo"),
                "-n",
                "n.net.xml",
                "-r",
                "r.rou.xml",
                "--fcd-output",
                name,
                "--end",
                "40",
                "--no-step-log",
            ],
            cwd=d,
            check=True,
            capture_output=True,
        )
        out[name] = d / name
    out["routes"] = d / "r.rou.xml"
    return out


def test_readers_agree_on_one_sumo_run(sumo_fcd):
    frames = {k: F.read_fcd(p) for k, p in sumo_fcd.items() if k != "routes"}
    ref = frames["fcd.parquet"]
    assert list(ref.columns) == list(F.FCD_COLUMNS)
    assert len(ref) > 50 and set(ref["id"]) == {"v0", "v1", "v2"}
    for name, df in frames.items():
        assert list(df.columns) == list(F.FCD_COLUMNS), name
        assert df["id"].tolist() == ref["id"].tolist(), name
        assert df["type"].tolist() == ref["type"].tolist(), name
        np.testing.assert_array_equal(df["time"], ref["time"])
        # XML and CSV carry SUMO's default 2 decimals, Parquet full precision
        for c in ("x", "y", "angle", "speed"):
            np.testing.assert_allclose(df[c], ref[c], atol=0.006, err_msg=f"{name} {c}")


def test_front_bumper_to_centre_by_vtype(sumo_fcd):
    lengths = F.vtype_lengths(sumo_fcd["routes"])
    # the file's vTypes and SUMO's built-in types (issue 12: lengths= knew only the first)
    assert lengths == {
        "car": 4.5,
        "bus": 12.0,
        "DEFAULT_VEHTYPE": 5.0,
        "DEFAULT_PEDTYPE": 0.215,
        "DEFAULT_BIKETYPE": 1.6,
        "DEFAULT_TAXITYPE": 5.0,
        "DEFAULT_RAILTYPE": 135.0,
    }
    front = F.read_fcd(sumo_fcd["fcd.parquet"])
    centre = F.read_fcd(sumo_fcd["fcd.parquet"], lengths=sumo_fcd["routes"])
    by_map = F.read_fcd(sumo_fcd["fcd.xml"], lengths={"car": 4.5, "bus": 12.0})
    # every car drives along the straight edge a -> b, so its front bumper is half its
    # length ahead of its centre along (300, 100) / |(300, 100)|: the centre lies behind
    along = np.array([300.0, 100.0]) / np.hypot(300.0, 100.0)
    half = 0.5 * front["type"].map({"car": 4.5, "bus": 12.0}).to_numpy()
    behind = front[["x", "y"]].to_numpy() - half[:, None] * along
    np.testing.assert_allclose(centre[["x", "y"]], behind, atol=1e-6)
    assert (front.groupby("id")["x"].diff().dropna() >= 0).all()  # they drive a -> b
    np.testing.assert_allclose(by_map[["x", "y"]], centre[["x", "y"]], atol=0.01)
    with pytest.raises(ConfigError, match="bus"):
        F.read_fcd(sumo_fcd["fcd.csv"], lengths={"car": 4.5})


def test_sumo_run_lengths_from_the_scenario_files(sumo_fcd, tmp_path):
    d = sumo_fcd["routes"].parent
    cfg = tmp_path / "s.sumocfg"
    cfg.write_text(
        f'<configuration><input><route-files value="{d / "r.rou.xml"}"/></input></configuration>'
    )
    summary = {
        "backend": "sumo",
        "scale_m": 0.02,
        "scenario": str(cfg),
        "config": {"world": {"car_length": 260.0}},
    }
    table = F.fcd_lengths(summary)
    assert table["car"] == 4.5 and table["bus"] == 12.0 and table["other"] == 5.2
    fcd = F.read_fcd(sumo_fcd["fcd.parquet"], lengths=table)
    ref = F.read_fcd(sumo_fcd["fcd.parquet"], lengths=sumo_fcd["routes"])
    np.testing.assert_allclose(fcd[["x", "y"]], ref[["x", "y"]])
    summary["scenario"] = str(tmp_path / "missing.sumocfg")
    assert F.fcd_lengths(summary) == pytest.approx(5.2)
    assert F.fcd_lengths({"config": {"world": {"car_length": 260.0}}}) == 260.0


def test_bad_fcd_inputs_raise_config_error(tmp_path):
    with pytest.raises(ConfigError, match="nope.parquet"):
        F.read_fcd(tmp_path / "nope.parquet")
    bad = tmp_path / "bad.parquet"
    bad.write_bytes(b"not parquet")
    with pytest.raises(ConfigError, match="bad.parquet"):
        F.read_fcd(bad)
    with pytest.raises(ConfigError, match="unknown FCD format"):
        (tmp_path / "x.txt").write_text("x")
        F.read_fcd(tmp_path / "x.txt")
    with pytest.raises(ConfigError, match="no run folder"):
        A.read_run(tmp_path / "missing")
    assert main(["analyse", str(tmp_path / "missing")]) == 2


@pytest.mark.parametrize(
    "name, text",
    [
        ("empty.xml", "<fcd-export>\n</fcd-export>\n"),
        (
            "empty.csv",
            "timestep_time;vehicle_id;vehicle_x;vehicle_y;vehicle_angle;vehicle_speed;"
            "vehicle_type\n",
        ),
    ],
)
def test_analyse_of_an_empty_fcd_is_one_line_and_exit_2(tmp_path, capsys, name, text):
    path = tmp_path / name
    path.write_text(text)
    out = tmp_path / "figures"
    assert main(["analyse", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"bridge analyse: error: {path} holds no vehicle positions"]
    assert not out.exists()


# -- hand-made encounters ------------------------------------------------------------


def test_arrivals_from_a_hand_made_trace():
    # car 'a' arrives at steps 3 and 7, car 'b' (joins at step 2) at step 5
    rows = []
    for step in range(10):
        rows.append(("a", step, 0.0 if step <= 3 else (1.0 if step <= 7 else 2.0), step in (3, 7)))
        if step >= 2:
            rows.append(("b", step, 5.0 if step <= 5 else 6.0, step == 5))
    tr = pd.DataFrame(rows, columns=["id", "step", "dest_x", "arrived"]).assign(dest_y=0.0)
    arr = A.arrivals(tr)
    assert arr.sort_values(["id", "step"]).values.tolist() == [
        ["a", 3, 4],
        ["a", 7, 4],
        ["b", 5, 4],
    ]
    # every 2nd step kept: arrivals found from the destination change, to within 2 steps
    sub = A.arrivals(tr[tr["step"] % 2 == 0])
    assert sorted(sub["id"]) == ["a", "a", "b"]


def test_saturated_learners_from_a_hand_made_trace():
    """Rows at the top speed sigma(sqrt 2) v_max count, per learner; a speed 1e-7 off the
    top, or a baseline's row (no loss) at the top, does not."""
    top = 1.0 / (1.0 + math.exp(-math.sqrt(2.0)))
    rows = []
    for step in range(10):
        a = top if 2 <= step <= 5 else 0.6
        rows.append(("a", step, a * 0.6, a * 0.8, 1.0))  # (0.6, 0.8): a unit direction
        rows.append(("b", step, 0.0, top if step >= 7 else 0.55, 1.0))
        rows.append(("c", step, top * (1 + 1e-7), 0.0, 1.0))
        rows.append(("d", step, top, 0.0, math.nan))  # a baseline
    tr = pd.DataFrame(rows, columns=["id", "step", "vx", "vy", "H"])
    sat = A.saturated(tr)
    assert sat.to_dict("records") == [
        {"id": "a", "rows": 4, "first": 2, "last": 5, "at_end": False},
        {"id": "b", "rows": 3, "first": 7, "last": 9, "at_end": True},
    ]


def test_a_saturated_network_spins_its_car_and_is_counted():
    """Output biases of 1e3 put z = (1, 1) (tanh(200)): the car moves at the top speed with
    its velocity 45 degrees left of its heading, so the heading turns 45 degrees every
    step; the trace's rows of it are the saturated ones, the other cars' are not."""
    from bridge import ModelConfig, RunConfig, WorldConfig, kinematic_world

    sim = kinematic_world(RunConfig(model=ModelConfig(), world=WorldConfig(n=4, size=3000), seed=2))
    pop = sim.population
    k = pop.slots_of(["1"])[0]
    pop.b[k, 24:] = 1e3
    recs = [sim.step() for _ in range(12)]
    ids = list(recs[0].ids)
    j = ids.index("1")

    def turn(a, b):  # degrees from heading a to heading b, counter-clockwise
        return math.degrees(math.atan2(a[0] * b[1] - a[1] * b[0], a[0] * b[0] + a[1] * b[1]))

    turns = [turn(r.heading[j], r.heading_next[j]) for r in recs]
    assert np.allclose(turns, 45.0, atol=1e-9)
    top = 1.0 / (1.0 + math.exp(-math.sqrt(2.0)))
    speeds = [float(np.hypot(*r.v_next[j])) for r in recs]
    assert np.allclose(speeds, top, rtol=1e-12, atol=0)
    rows = [
        (i, step, *r.v[q], r.loss[q, 0]) for step, r in enumerate(recs) for q, i in enumerate(r.ids)
    ]
    tr = pd.DataFrame(rows, columns=["id", "step", "vx", "vy", "H"])
    sat = A.saturated(tr)
    assert sat["id"].tolist() == ["1"] and sat["first"].tolist() == [1]  # v(0) is the spawn's
    assert sat["rows"].tolist() == [11] and sat["at_end"].tolist() == [True]


def test_the_run_names_its_saturated_learners_and_no_baseline():
    """``Coupling.saturated_ids``: the learner with saturated outputs, not the straight
    drivers beside it moving at that same top speed; a run of straight drivers alone at it
    names none."""
    from bridge import RunConfig, WorldConfig, kinematic_world
    from bridge.core.config import PolicyConfig
    from bridge.sim.backend import KinematicBackend
    from bridge.sim.coupling import Coupling

    top = 1.0 / (1.0 + math.exp(-math.sqrt(2.0)))
    straight = (("straight.speed", top),)
    ids = [str(i) for i in range(6)]
    kinds = {i: ("straight" if int(i) % 2 else "learned") for i in ids}
    config = RunConfig(
        world=WorldConfig(n=6, size=3000), seed=4, policy=PolicyConfig("learned", straight)
    )
    sim = Coupling(
        KinematicBackend(ids, 260.0, 140.0),
        config,
        assign=lambda got: [kinds[i] for i in got],
        uses=("straight",),
    )
    rec = sim.step()
    odd = np.array([kinds[i] == "straight" for i in rec.ids])
    assert np.allclose(np.hypot(*rec.v_next[odd].T), top, rtol=1e-12, atol=0)  # at the top
    sim.step()
    assert sim.saturated_ids() == []
    sim.population.b[sim.population.slots_of(["2"])[0], 24:] = -1e3  # z = (-1, -1)
    sim.run(3)
    assert sim.saturated_ids() == ["2"]
    alone = RunConfig(
        world=WorldConfig(n=4, size=3000), seed=4, policy=PolicyConfig("straight", straight)
    )
    only = kinematic_world(alone)
    only.run(3)
    assert only.saturated_ids() == []


def run_with_a_saturated_learner(out, steps: int, **model):
    """A 4-car run into ``out`` whose learner "1" has output biases of 1e3 (saturated
    from its first step); the runner's result."""
    from bridge import ModelConfig, RunConfig, WorldConfig, kinematic_world
    from bridge.core.config import OutputConfig
    from bridge.sim.runner import execute, prepare_out

    config = RunConfig(
        model=ModelConfig(**model),
        world=WorldConfig(n=4, size=3000),
        seed=2,
        steps=steps,
        output=OutputConfig(quiet=True),
    )

    def make(trace):
        sim = kinematic_world(config, trace=trace)
        sim.population.b[sim.population.slots_of(["1"])[0], 24:] = 1e3
        return sim

    return execute(make, config, prepare_out(out))


def test_a_run_s_summary_lists_its_saturated_learners(tmp_path):
    """A run whose learner "1" has saturated outputs: ``summary.json`` names it, the
    printed table shows it."""
    from bridge.sim.runner import summary_table

    result = run_with_a_saturated_learner(tmp_path / "r", 5)
    assert result.summary["saturated_at_end"] == ["1"]
    saved = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert saved["saturated_at_end"] == ["1"]
    row = [r for r in summary_table(saved).splitlines() if "saturated at the end" in r]
    assert row and row[0].split()[-1] == "1"


def test_analyse_counts_saturation_at_the_run_s_own_top_speed(tmp_path):
    """A run at v_max = 2 (the Python API's ModelConfig) whose learner "1" is saturated:
    its summary names it, and ``bridge analyse`` of its folder counts it at that run's top
    speed (at v_max = 1's it would count none)."""
    result = run_with_a_saturated_learner(tmp_path / "r", 6, v_max=2.0)
    assert result.summary["saturated_at_end"] == ["1"]
    assert main(["analyse", str(tmp_path / "r"), "--out", str(tmp_path / "a")]) == 0
    m = json.loads((tmp_path / "a" / "metrics.json").read_text())
    assert (m["saturated_cars"], m["saturated_at_end"]) == (1, 1)
    assert m["saturated_rows"] == 5  # steps 1-5: the state at step 0 is the spawn's


# -- a small real run, end to end ----------------------------------------------------


@pytest.fixture(scope="module")
def small_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("run") / "r"
    rc = main(
        [
            "kinematic",
            "--n",
            "8",
            "--size",
            "900",
            "--steps",
            "60",
            "--seed",
            "3",
            "--out",
            str(out),
            "--quiet",
        ]
    )
    assert rc == 0
    return out


def test_read_run_fcd_centres_match_the_trace(small_run):
    run = A.read_run(small_run)
    assert run.mean_loss.shape == (60, 4)
    tr = run.trace.sort_values(["step", "id"]).reset_index(drop=True)
    fcd = run.fcd[run.fcd["time"] < 60].sort_values(["time", "id"]).reset_index(drop=True)
    np.testing.assert_allclose(fcd[["x", "y"]], tr[["x", "y"]], atol=1e-9)
    np.testing.assert_allclose(run.mean_loss[:, 0], tr.groupby("step")["H"].mean(), rtol=1e-12)
    # the raw fcd.parquet is front bumper + navigational degrees
    raw = F.read_fcd(small_run / "fcd.parquet")
    raw = raw[raw["time"] < 60].sort_values(["time", "id"]).reset_index(drop=True)
    # computed here, not with bridge.core.units: 130 ahead along the heading; the angle
    # clockwise from north in degrees, in [0, 360)
    hx, hy = tr["hx"].to_numpy(), tr["hy"].to_numpy()
    np.testing.assert_allclose(raw["x"], tr["x"] + 130.0 * hx, rtol=1e-12)
    np.testing.assert_allclose(raw["y"], tr["y"] + 130.0 * hy, rtol=1e-12)
    angle = np.degrees(np.arctan2(hx, hy)) % 360.0
    np.testing.assert_allclose(raw["angle"], angle, atol=1e-9)
    # the front is ahead in the direction of travel once the cars move
    moving = tr["step"] > 0
    ahead = (raw["x"] - tr["x"]) * tr["vx"] + (raw["y"] - tr["y"]) * tr["vy"]
    assert (ahead[moving] > 0).all()


def test_collisions_match_the_run_loop(small_run):
    run = A.read_run(small_run)
    an = A.analyse(run.states(), run.trace)
    m = run.summary["metrics"]
    assert an.metrics["collision_events"] == m["collision_events"]
    assert an.metrics["overlap_pair_steps"] == m["overlap_pair_steps"]
    assert m["overlap_pair_steps"] > 0  # the crowded world really tests something
    assert an.metrics["min_centre_distance"] == pytest.approx(m["min_centre_distance"])
    assert an.metrics["arrivals"] == m["arrivals"]


def test_an_fcd_holds_one_state_more_than_the_run_counted(tmp_path):
    # the run's metrics count the state each step starts from (steps 0..N-1); its FCD also
    # holds the state after the last step, so analysing the FCD can count more: here
    # (seed 3, 61 steps) one collision event begins in that last frame
    out = tmp_path / "r"
    args = ["kinematic", "--n", "8", "--size", "900", "--steps", "61", "--seed", "3"]
    assert main([*args, "--out", str(out), "--quiet"]) == 0
    m = json.loads((out / "summary.json").read_text())["metrics"]
    raw = F.read_fcd(out / "fcd.parquet")
    assert raw["time"].nunique() == 61 + 1
    st = A.states_from_fcd(F.fcd_centres(raw, 260.0), 260.0, 140.0)
    last = st["time"].max()
    full = A.analyse(st)
    assert A.analyse(st[st["time"] < last]).metrics["collision_events"] == m["collision_events"]
    began_last = int((full.collisions["t_start"] == last).sum())
    assert began_last == 1
    assert full.metrics["collision_events"] == m["collision_events"] + began_last


def test_analyse_command_end_to_end(small_run, tmp_path, capsys):
    out = tmp_path / "fig"
    assert main(["analyse", str(small_run), "--out", str(out), "--animate", "--stride", "5"]) == 0
    text = capsys.readouterr().out
    assert "collision events" in text and "tau" in text
    assert "passes within reach" in text and "p, exact by simulation" in text
    for name in (
        "loss.png",
        "encounters.png",
        "sides.png",
        "animation.gif",
        "metrics.json",
        "encounters.csv",
        "collisions.csv",
    ):
        assert (out / name).stat().st_size > 0, name
    m = json.loads((out / "metrics.json").read_text())
    assert (
        m["collision_events"]
        == json.loads((small_run / "summary.json").read_text())["metrics"]["collision_events"]
    )
    assert m["rule_passes"] == len(E.passes(A.analyse(A.read_run(small_run).states()).encounters))
    assert "learners with saturated outputs" in text
    assert json.loads((small_run / "summary.json").read_text())["saturated_at_end"] == []
    assert m["saturated_cars"] == len(A.saturated(A.read_run(small_run).trace))
    # an FCD file alone works as well
    assert main(["analyse", str(small_run / "fcd.parquet"), "--out", str(tmp_path / "f")]) == 0
    assert (tmp_path / "f" / "encounters.png").is_file()


def test_the_metrics_table_says_no_fit_rather_than_a_tau():
    text = A.metrics_table(
        {"tau": float("nan"), "tau_r2": 0.1, "tau_fit": "no fit: R^2 = 0.10 < 0.5"}
    )
    assert "no fit: R^2 = 0.10 < 0.5" in text and "nan" not in text
    assert "14.9 (R^2 0.88)" in A.metrics_table({"tau": 14.9, "tau_r2": 0.88, "tau_fit": "ok"})


def test_read_run_takes_the_loss_history_from_loss_parquet(small_run):
    run = A.read_run(small_run)
    t = pq.read_table(small_run / "loss.parquet")
    assert run.loss_steps.tolist() == t["step"].to_pylist() == list(range(60))
    np.testing.assert_array_equal(run.mean_loss[:, 2], t["H1"].to_numpy())
    ckpt = A.last_checkpoint(small_run)
    np.testing.assert_array_equal(A.checkpoint_mean_loss(ckpt), run.mean_loss)


def test_a_run_folder_from_before_loss_parquet_reads_its_checkpoint_s_history(small_run, tmp_path):
    """An old folder: no loss.parquet, the history inside the checkpoint's metrics."""
    old = tmp_path / "old"
    shutil.copytree(small_run, old)
    (old / "loss.parquet").unlink()
    ckpt = A.last_checkpoint(old)
    with np.load(ckpt) as z:
        arrays = {k: z[k] for k in z.files if k != "meta"}
        meta = json.loads(str(z["meta"]))
    history = np.arange(240.0).reshape(60, 4) / 7.0
    meta["metrics"] = {"mean_loss": history.tolist(), "trip_times": []}
    np.savez(ckpt, meta=np.array(json.dumps(meta)), **arrays)
    run = A.read_run(old)
    np.testing.assert_array_equal(run.mean_loss, history)
    assert run.loss_steps.tolist() == list(range(60))
