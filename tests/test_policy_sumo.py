"""Policies in SUMO: one scenario mixing learned cars, ORCA cars and SUMO-driven cars;
bridge.policy and policy parameters on a vType, their errors."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bridge.cli import main
from bridge.sim.evaluation import Evaluation

ROOT = Path(__file__).resolve().parents[1]
MIXED = ROOT / "scenarios" / "mixed.sumocfg"


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    out = tmp_path_factory.mktemp("mixed") / "run"
    assert (
        main(["run", str(MIXED), "--steps", "1000", "--evaluate", "--quiet", "--out", str(out)])
        == 0
    )
    return out


def test_a_mixed_scenario_drives_each_vtype_by_its_policy(mixed):
    s = json.loads((mixed / "summary.json").read_text())
    assert s["status"] == "completed"
    assert s["policy_of_type"] == {"autonomous": "learned", "orca_car": "orca"}
    t = pd.read_parquet(mixed / "trace.parquet")
    learned = t["id"].astype(int) % 2 == 0  # mixed.rou.xml: even ids learn
    assert t.loc[learned, ["phi1", "H"]].notna().all().all()
    assert t.loc[~learned, ["phi1", "H"]].isna().all().all()  # ORCA has no invariants
    speed = np.hypot(t["vx"], t["vy"])
    assert speed[~learned & (t.step > 10)].max() <= 0.8045  # ORCA's max speed: 0.804 v_max
    fcd = pd.read_parquet(mixed / "fcd.parquet")
    assert fcd["vehicle_id"].str.startswith("car_").any()  # SUMO drives the road's cars


def test_a_mixed_scenario_counts_each_kind_apart(mixed):
    m = json.loads((mixed / "summary.json").read_text())["metrics"]
    kinds = {
        k[len("collision_events[") : -1]: v
        for k, v in m.items()
        if k.startswith("collision_events[")
    }
    assert kinds, "no collision at all in 1000 steps: the test sees nothing"
    # two independent counters: the run's learner-learner / learner-sensed totals and the
    # per-kind tally must agree
    driven = sum(v for k, v in kinds.items() if "sensed" not in k)
    assert driven == m["collision_events"]
    assert sum(v for k, v in kinds.items() if "sensed" in k) == m["sensed_collision_events"]
    pair_steps = {k: v for k, v in m.items() if k.startswith("overlap_pair_steps[")}
    assert sum(v for k, v in pair_steps.items() if "sensed" not in k) == m["overlap_pair_steps"]


def test_count_kinds_by_hand():
    e = Evaluation(1.0, 0.5636, 130.0, 260.0)
    ids = np.array(["a", "b", "c", "x"], dtype=object)
    kinds = np.array(["learned", "orca", "orca", "sensed"], dtype=object)
    e.count_kinds(ids, kinds, np.array([[0, 1], [1, 2]]))
    e.count_kinds(ids, kinds, np.array([[0, 1], [2, 3]]))  # a-b goes on, c-x starts
    e.count_kinds(ids[[1, 0, 2, 3]], kinds[[1, 0, 2, 3]], np.array([[0, 1]]))  # reordered
    s = e.summary()
    assert s["collision_events[learned|orca]"] == 1 and s["overlap_pair_steps[learned|orca]"] == 3
    assert s["collision_events[orca|orca]"] == 1 and s["collision_events[orca|sensed]"] == 1


def write_variant(tmp_path: Path, old: str, new: str) -> Path:
    for f in ROOT.joinpath("scenarios").glob("mixed.*"):
        (tmp_path / f.name).write_text(f.read_text())
    (tmp_path / "mixed.sumocfg").write_text(
        (tmp_path / "mixed.sumocfg").read_text().replace("../nets/", f"{ROOT}/nets/")
    )
    add = (tmp_path / "mixed.add.xml").read_text()
    assert old in add
    (tmp_path / "mixed.add.xml").write_text(add.replace(old, new))
    return tmp_path / "mixed.sumocfg"


@pytest.mark.parametrize(
    "old, new, words",
    [
        ('value="orca"/>', 'value="rvo"/>', "unknown policy 'rvo' (valid: learned, straight"),
        (
            '"bridge.orca.time_horizon" value="100"',
            '"bridge.orca.time_horizon" value="-1"',
            "param bridge.orca.time_horizon: policy parameter orca.time_horizon must be a number",
        ),
        (
            '"bridge.orca.time_horizon"',
            '"bridge.orca.horizon"',
            "unknown parameter bridge.orca.horizon",
        ),
    ],
)
def test_bad_policy_settings_name_the_key_and_the_file(tmp_path, capsys, old, new, words):
    cfg = write_variant(tmp_path, old, new)
    assert main(["run", str(cfg), "--steps", "2", "--quiet", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert words in err and "mixed.add.xml" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_set_policy_drives_every_learning_type(tmp_path):
    out = tmp_path / "s"
    assert (
        main(
            [
                "run",
                str(MIXED),
                "--steps",
                "20",
                "--set",
                "policy=straight",
                "--quiet",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    s = json.loads((out / "summary.json").read_text())
    assert s["config"]["policy"]["name"] == "straight"
    assert set(s["policy_of_type"].values()) == {"straight"}


def test_circle_in_sumo_leaves_as_in_the_standalone_world(tmp_path):
    """circle-12 with straight cars: SUMO removes each car at its antipode, at the same
    step as the standalone world."""
    a, b = tmp_path / "sumo", tmp_path / "kin"
    cfg = ROOT / "scenarios" / "circle-12.sumocfg"
    assert (
        main(
            [
                "run",
                str(cfg),
                "--set",
                "policy=straight",
                "--steps",
                "5100",
                "--evaluate",
                "--quiet",
                "--out",
                str(a),
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "kinematic",
                "--preset",
                "circle-12",
                "--policy",
                "straight",
                "--steps",
                "5100",
                "--evaluate",
                "--quiet",
                "--out",
                str(b),
            ]
        )
        == 0
    )
    sa, sb = (json.loads((d / "summary.json").read_text())["metrics"] for d in (a, b))
    assert sa["arrivals"] == sb["arrivals"] == 12
    assert sa["all_arrived_step"] == sb["all_arrived_step"] == 5093  # ceil(2870 / cruise)
    t = pd.read_parquet(a / "trace.parquet")
    assert t["step"].max() == 5092  # nobody left to trace after the last arrival
    fcd = pd.read_parquet(a / "fcd.parquet")
    assert fcd["vehicle_id"].notna().all()  # (SUMO's own FCD writes empty frames)
    assert 509.2 < fcd["timestep_time"].max() < 509.5  # nobody is left to write


def test_a_mixed_scenario_resumes_with_each_car_on_its_policy(tmp_path):
    full, part = tmp_path / "full", tmp_path / "part"
    assert main(["run", str(MIXED), "--steps", "200", "--quiet", "--out", str(full)]) == 0
    assert main(["run", str(MIXED), "--steps", "100", "--quiet", "--out", str(part)]) == 0
    assert (
        main(
            [
                "run",
                str(MIXED),
                "--resume",
                str(part / "checkpoint-100.npz"),
                "--steps",
                "200",
                "--quiet",
            ]
        )
        == 0
    )
    a, b = (pd.read_parquet(d / "trace.parquet") for d in (full, part))
    m = a.merge(b, on=["step", "id"])
    assert len(m) == len(a) == len(b) == 20 * 200
    cols = ["x", "y", "vx", "vy"]
    diff = np.abs(m[[c + "_x" for c in cols]].to_numpy() - m[[c + "_y" for c in cols]].to_numpy())
    assert diff.max() < 1e-9  # SUMO's resume: exact to the unit round trip (README)
    orca = m["id"].astype(int) % 2 == 1
    assert m.loc[orca & (m.step >= 100), "phi1_y"].isna().all()  # still ORCA after resume
    assert m.loc[~orca & (m.step >= 100), "phi1_y"].notna().all()


def test_set_variant_in_sumo(tmp_path, capsys):
    cfg = ROOT / "scenarios" / "three-way.sumocfg"
    out = tmp_path / "v"
    assert (
        main(
            [
                "run",
                str(cfg),
                "--set",
                "variant=stabilised",
                "--steps",
                "3",
                "--quiet",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    m = json.loads((out / "summary.json").read_text())["config"]["model"]
    assert (m["inputs"], m["grad_clip"], m["lambda1"], m["lambda2"]) == ("log1p", 1.0, 3e7, 3e7)
    assert (
        main(
            [
                "run",
                str(cfg),
                "--set",
                "variant=stabilised",
                "--set",
                "lambda2=1e6",
                "--steps",
                "3",
                "--quiet",
                "--out",
                str(tmp_path / "w"),
            ]
        )
        == 2
    )
    assert "contradicts --variant stabilised" in capsys.readouterr().err


def test_a_resumed_run_keeps_the_policy_parameters_it_was_given(tmp_path):
    """`--set orca.*` of the first part holds after `--resume` (which takes no --set)."""
    full, part = tmp_path / "full", tmp_path / "part"
    given = ["--set", "orca.time_horizon=7", "--quiet"]
    assert main(["run", str(MIXED), "--steps", "60", *given, "--out", str(full)]) == 0
    assert main(["run", str(MIXED), "--steps", "30", *given, "--out", str(part)]) == 0
    assert (
        main(
            [
                "run",
                str(MIXED),
                "--resume",
                str(part / "checkpoint-30.npz"),
                "--steps",
                "60",
                "--quiet",
            ]
        )
        == 0
    )
    policy = json.loads((part / "summary.json").read_text())["config"]["policy"]
    assert policy == json.loads((full / "summary.json").read_text())["config"]["policy"]
    a, b = (pd.read_parquet(d / "trace.parquet") for d in (full, part))
    m = a.merge(b, on=["step", "id"])
    assert len(m) == len(a) == len(b)
    assert np.abs(m["x_x"] - m["x_y"]).max() < 1e-9 and np.abs(m["vx_x"] - m["vx_y"]).max() < 1e-9


@pytest.mark.pedestrians
@pytest.mark.parametrize(
    "policy", ["social-force", "collision-free-speed", "anticipation-velocity"]
)
def test_a_jupedsim_policy_drives_beside_sumo_s_moving_cars(tmp_path, policy):
    """JuPedSim's models in SUMO's crossing: each SUMO car the cars sense is a ghost agent
    walking on at its velocity. Its target, 1 km ahead, lay outside JuPedSim's walkable
    area, which failed the run at step 0 ("... is outside of accessible area"); the
    target is now on the same ray inside it."""
    out = tmp_path / "s"
    cfg = ROOT / "scenarios" / "crossing.sumocfg"
    args = ["run", str(cfg), "--steps", "150", "--set", f"policy={policy}", "--quiet"]
    assert main([*args, "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "completed" and s["sensed"]["vehicles"] > 0, s["message"]
    fcd = pd.read_parquet(out / "fcd.parquet")
    moving = fcd[(fcd["vehicle_type"] == "car") & (fcd["vehicle_speed"] > 0.1)]
    assert moving["vehicle_id"].nunique() > 0  # ghosts of cars that drove on
