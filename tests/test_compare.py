"""``bridge compare`` on the sweep engine: the grid, one trial = one ``bridge kinematic`` run
in a Ray worker, the table's numbers = the runs', resumable into the same ``--out``."""

import dataclasses
import glob
import json
import math
import os
import statistics

import numpy as np
import pandas as pd
import pytest
from conftest import kill_after_finished

from bridge.cli import main
from bridge.core.config import ModelConfig, PolicyConfig
from bridge.core.errors import ConfigError
from bridge.core.variants import VARIANTS
from bridge.experiments import compare
from bridge.policies.base import CRUISE
from bridge.sim.presets import get_preset
from bridge.sim.standalone import kinematic_world

STEPS = 150
GRID = [
    "compare",
    "--policies",
    "stabilised,straight",
    "--scenarios",
    "polygon,circle-12",
    "--seeds",
    "2",
    "--steps",
    str(STEPS),
    "--cpus",
    "2",
    "--quiet",
]


@pytest.fixture(scope="module")
def grid(tmp_path_factory, ray_local):
    out = tmp_path_factory.mktemp("cmp") / "c"
    assert main([*GRID, "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def leaving(tmp_path_factory, ray_local):
    """head-on at its own length: long enough for the cars to arrive (and leave)."""
    out = tmp_path_factory.mktemp("cmp") / "h"
    assert (
        main(
            [
                "compare",
                "--policies",
                "stabilised,straight",
                "--scenarios",
                "head-on",
                "--seeds",
                "1",
                "--cpus",
                "2",
                "--quiet",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    return out


def twice_free_flow(layout) -> int:
    """Twice the free-flow steps of the longest trip (arrival radius 130, cruising speed)."""
    longest = max(math.dist(a, b) for a, b in zip(layout.r, layout.dest, strict=True))
    return math.ceil(2 * (longest - 130.0) / CRUISE)


def test_expand_is_the_full_grid_and_checks_names():
    t = compare.expand(["learned", "orca"], ["polygon", "head-on"], [0, 1, 2])
    assert len(t) == 12 and len(set(t)) == 12
    assert {(x.policy, x.scenario, x.seed) for x in t} == {
        (p, s, k) for p in ("learned", "orca") for s in ("polygon", "head-on") for k in range(3)
    }
    with pytest.raises(ConfigError, match="unknown policy 'rvo'.*stabilised"):
        compare.expand(["rvo"], ["polygon"], [0])
    with pytest.raises(ConfigError, match="unknown scenario 'ring'"):
        compare.expand(["orca"], ["ring"], [0])


def test_a_trial_is_a_kinematic_command_line():
    k = compare.Trial("stabilised", "head-on", 3).keys()
    assert k["variant"] == "stabilised" and "policy" not in k
    assert k["preset"] == "head-on" and k["on_arrival"] == "leave" and k["seed"] == 3
    # twice the free-flow time of the longer trip, measured on the preset's own layout
    assert k["steps"] == twice_free_flow(get_preset("head-on").place(ModelConfig(), 3)[0])
    k = compare.Trial("orca", "polygon", 0, steps=77).keys()
    assert k["policy"] == "orca" and "preset" not in k and k["steps"] == 77
    e = compare.engine_trial(compare.Trial("orca", "circle-12", 1))
    assert e.labels == {"scenario": "circle-12", "policy": "orca"}
    assert e.resolved["preset"] == "circle-12" and e.resolved["seed"] == 1


def test_set_items_reach_every_trial_as_its_command_reads_them():
    """``--set`` gives every grid point the same setting, in the run's grammar: a world
    key and a model key resolved as ``bridge kinematic --set`` resolves them, a scenario
    key handed to ``bridge run``; a key the grid sets itself is refused."""
    sets = ["route_hold=260", "grad_clip=1"]
    trials = compare.expand(["orca", "learned"], ["pillars"], [0, 1], sets=sets)
    for t in trials:
        resolved = compare.engine_trial(t).resolved
        assert resolved["route_hold"] == 260.0 and resolved["grad_clip"] == 1.0
    cfg = "scenarios/crossing.sumocfg"
    sumo = compare.engine_trial(compare.expand(["orca"], [cfg], [0], sets=["stay=30"])[0])
    assert sumo.keys["stay"] == 30.0 and sumo.resolved["stay"] == 30.0
    for key in ("policy=orca", "variant=safe", "seed=3", "steps=10", "preset=pillars"):
        with pytest.raises(ConfigError, match="--set"):
            compare.expand(["orca"], ["pillars"], [0], sets=[key])
    with pytest.raises(ConfigError, match="unknown key 'stay'"):  # no stay without SUMO
        compare.engine_trial(compare.expand(["orca"], ["pillars"], [0], sets=["stay=30"])[0])


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--set", "seed=3"], "--set: unknown key 'seed'"),
        (["--set", "policy=orca"], "--set policy: bridge compare sets it"),
        (["--set", "route_hold=-1", "--policies", "straight"], "route_hold must be >= 0"),
        (["--cpus", "0"], "--cpus must be >= 1, got 0"),
        (["--timeout", "0"], "--timeout must be > 0 seconds, got 0.0"),
        (["--policies", "rvo"], "unknown policy 'rvo'"),
    ],
)
def test_bad_engine_flags_exit_2_before_anything_runs(tmp_path, capsys, flags, message):
    out = tmp_path / "never"
    assert (
        main(["compare", "--scenarios", "polygon", "--seeds", "1", "--out", str(out), *flags]) == 2
    )
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_on_arrival_needs_a_preset(capsys):
    assert main(["kinematic", "--on-arrival", "leave", "--steps", "1", "--quiet"]) == 2
    assert "--on-arrival needs --preset" in capsys.readouterr().err


def _same(value, got, key):
    if value is None or (isinstance(value, float) and math.isnan(value)):
        assert pd.isna(got), key
    else:
        assert got == value, key


def _row(grid, policy, scenario, seed):
    rows = pd.read_parquet(grid / "results.parquet")
    row = rows[(rows.policy == policy) & (rows.scenario == scenario) & (rows.seed == seed)]
    assert len(row) == 1
    return row.iloc[0]


@pytest.mark.parametrize(
    "policy, scenario, seed, cli",
    [
        ("straight", "polygon", 1, ["--policy", "straight"]),
        ("stabilised", "circle-12", 0, ["--variant", "stabilised", "--preset", "circle-12"]),
    ],
)
def test_a_row_equals_the_individual_run(grid, tmp_path, policy, scenario, seed, cli):
    # the individual run keeps every step in its trace, the comparison's every 10th
    out = tmp_path / "one"
    assert (
        main(
            [
                "kinematic",
                *cli,
                "--seed",
                str(seed),
                "--steps",
                str(STEPS),
                "--evaluate",
                "--quiet",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    single = json.loads((out / "summary.json").read_text())["metrics"]
    row = _row(grid, policy, scenario, seed)
    for key, value in single.items():
        _same(value, row[key], key)


@pytest.mark.parametrize("policy", ["straight", "stabilised"])
def test_a_leaving_preset_row_equals_an_in_process_run_of_its_layout(leaving, policy):
    """head-on with every car leaving at its goal, built here from the preset's layout
    (not from compare's command line) and run in this process for its own length."""
    model = VARIANTS["stabilised"].apply(ModelConfig()) if policy == "stabilised" else ModelConfig()
    p = get_preset("head-on")
    layout, _ = p.place(model, 0)
    layout = dataclasses.replace(layout, on_arrival="leave")
    steps = twice_free_flow(layout)
    name = "learned" if policy == "stabilised" else policy
    config = dataclasses.replace(p.config(model, steps=steps, seed=0), policy=PolicyConfig(name))
    coupling = kinematic_world(config, initial=layout, evaluate=True)
    coupling.run(steps)
    coupling.close()
    expected = coupling.summary()
    assert expected["arrivals"] == 2  # each car arrived once, then left
    row = _row(leaving, policy, "head-on", 0)
    assert row["steps_done"] == coupling.step_index == steps
    for key, value in expected.items():
        _same(value, row[key], key)


def test_the_table_is_mean_and_sd_of_the_rows(grid):
    rows = pd.read_parquet(grid / "results.parquet")
    text = (grid / "table.md").read_text()
    sub = rows[(rows.policy == "straight") & (rows.scenario == "polygon")]
    xs = sub["collision_events_per_1000"].tolist()
    cell = f"{statistics.mean(xs):.3f} ± {statistics.stdev(xs):.3f}"
    line = next(
        ln for ln in text.split("### polygon")[1].splitlines() if ln.startswith("| straight |")
    )
    assert cell in line.split("|")[4]
    arr = sub["arrivals"].tolist()
    assert f"{statistics.mean(arr):.1f} ± {statistics.stdev(arr):.1f}" in line
    assert (grid / "compare.png").stat().st_size > 10_000


def test_rows_come_through_ray_workers(grid):
    rows = pd.read_parquet(grid / "results.parquet")
    assert len(rows) == 8 and set(rows["status"]) == {"completed"}
    assert os.getpid() not in set(rows["pid"])  # run in Ray's worker processes, not here
    for d in rows["dir"]:  # each a bridge kinematic run folder of its own
        assert (grid / os.path.basename(d) / "summary.json").is_file()


def test_a_rerun_into_the_same_out_runs_nothing_again(grid, capsys):
    stamps = {p: os.stat(p).st_mtime_ns for p in glob.glob(str(grid / "*" / "summary.json"))}
    assert len(stamps) == 8
    before = pd.read_parquet(grid / "results.parquet")
    assert main([*GRID, "--out", str(grid)]) == 0
    assert {p: os.stat(p).st_mtime_ns for p in stamps} == stamps
    after = pd.read_parquet(grid / "results.parquet")
    cols = [c for c in before.columns if c not in ("trial_time_s", "host", "pid")]
    pd.testing.assert_frame_equal(before[cols], after[cols])


def test_a_killed_compare_rerun_repeats_no_finished_trial(tmp_path):
    out = tmp_path / "killed"
    argv = [
        "compare",
        "--policies",
        "stabilised,straight",
        "--scenarios",
        "polygon",
        "--seeds",
        "4",
        "--steps",
        "1500",
        "--cpus",
        "2",
        "--quiet",
        "--out",
        str(out),
    ]
    finished = kill_after_finished(argv, out)
    assert 2 <= len(finished) < 8, "the kill should land mid-comparison"
    assert not (out / "table.md").exists()
    assert main(argv) == 0
    rows = pd.read_parquet(out / "results.parquet")
    assert len(rows) == 8 and set(rows["status"]) == {"completed"}
    for p, stamp in finished.items():  # no finished trial was run again
        assert os.stat(p).st_mtime_ns == stamp
    text = (out / "table.md").read_text()
    assert text.count("| straight | 4 |") == 1 and text.count("| stabilised | 4 |") == 1


def test_trials_past_their_timeout_are_rows_and_the_outputs_are_written(tmp_path, ray_local):
    out = tmp_path / "t"
    assert (
        main(
            [
                "compare",
                "--policies",
                "straight",
                "--scenarios",
                "polygon,circle-12",
                "--seeds",
                "1",
                "--steps",
                "2000000",
                "--timeout",
                "4",
                "--cpus",
                "2",
                "--quiet",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    rows = pd.read_parquet(out / "results.parquet")
    assert list(rows["status"]) == ["timeout", "timeout"]
    text = (out / "table.md").read_text()
    for scenario in ("polygon", "circle-12"):
        part = text.split(f"### {scenario}")[1].split("###")[0]
        assert "- straight seed 0: timeout — no result after 4 s" in part
        assert "| straight | 1 | 0 | n/a |" in part
    assert (out / "compare.png").is_file()


def test_the_table_lists_a_failed_trial_and_leaves_its_cells_out():
    ok = {
        "policy": "orca",
        "scenario": "circle-12",
        "seed": 0,
        "status": "completed",
        "message": "",
        "arrivals": 12.0,
        "collision_events_per_1000": 0.0,
    }
    bad = {
        "policy": "orca",
        "scenario": "circle-12",
        "seed": 1,
        "status": "failed",
        "message": "RuntimeError: boom",
        "arrivals": np.nan,
    }
    text = compare.table([ok, bad])
    assert text.startswith("### circle-12")
    given = (("route_hold", 260.0), ("walls", True), ("sense", "all"))
    head = compare.table([ok], given).splitlines()[0]
    assert head == "Every run with --set `route_hold=260`, `walls=on`, `sense=all`."
    assert "- orca seed 1: failed — RuntimeError: boom" in text
    line = next(ln for ln in text.splitlines() if ln.startswith("| orca |"))
    assert "12.0 ± 0.0 (1/2)" in line and line.startswith("| orca | 2 | 0 |")


def test_a_user_s_sumo_scenario_is_compared_by_bridge_runs_on_paired_spawns(tmp_path, ray_local):
    """``--scenarios`` takes a .sumocfg: every point is a ``bridge run`` of it (SUMO's cars
    crossing the area), the learners driven by the entry, the same spawns under every
    policy for a seed (others for another seed), a row equal to that run done by hand, and
    the table adds the learner-SUMO vehicle and learner-person events."""
    cfg, out = "scenarios/crossing.sumocfg", tmp_path / "c"
    grid = ["compare", "--policies", "lasting,orca", "--scenarios", cfg, "--seeds", "2"]
    assert main([*grid, "--steps", "40", "--cpus", "2", "--quiet", "--out", str(out)]) == 0
    frame = pd.read_parquet(out / "results.parquet")
    assert len(frame) == 4 and set(frame["status"]) == {"completed"}
    first = {}
    for folder in sorted(p for p in out.iterdir() if p.is_dir()):
        summary = json.loads((folder / "summary.json").read_text())
        assert summary["scenario"].endswith("crossing.sumocfg")  # a bridge run
        trace = pd.read_parquet(folder / "trace.parquet")
        start = trace[trace["step"] == 0].sort_values("id")[["id", "x", "y", "dest_x", "dest_y"]]
        first.setdefault(summary["seed"], []).append(start.reset_index(drop=True))
    assert sorted(first) == [0, 1] and all(len(v) == 2 for v in first.values())
    for starts in first.values():
        pd.testing.assert_frame_equal(starts[0], starts[1])
    assert not first[0][0][["x", "y"]].equals(first[1][0][["x", "y"]])
    single = tmp_path / "one"
    by_hand = [cfg, "--set", "policy=orca", "--seed", "1", "--steps", "40", "--evaluate"]
    assert main(["run", *by_hand, "--trace-every", "10", "--quiet", "--out", str(single)]) == 0
    row = _row(out, "orca", cfg, 1)
    for key, value in json.loads((single / "summary.json").read_text())["metrics"].items():
        _same(value, row[key], key)
    table = (out / "table.md").read_text()
    assert f"### {cfg}" in table and "learner-vehicle events | learner-person events |" in table
    assert main(["compare", "--scenarios", "nowhere.sumocfg", "--seeds", "1"]) == 2


def test_the_table_says_once_each_warning_its_runs_gave(tmp_path, ray_local):
    """The runs' warnings stayed in their summaries, out of sight: a variant's lambda
    taken raw in a 5-unit car's scenario sent every car off the plaza with nothing on the
    table to say why. A SUMO scenario's table now lists each warning its runs gave, once
    (the buildings scenario's car is outside the paper's regime: both runs say so); a
    kinematic table has none."""
    cfg, out = "scenarios/buildings.sumocfg", tmp_path / "c"
    grid = ["compare", "--policies", "straight", "--scenarios", f"{cfg},circle-12"]
    assert main([*grid, "--seeds", "2", "--steps", "5", "--quiet", "--out", str(out)]) == 0
    table = (out / "table.md").read_text()
    sumo, kinematic = table.split("### circle-12")
    said = [line for line in sumo.splitlines() if line.startswith("- warned: ")]
    assert len(said) == 1 and "the learners' car is 5 units long" in said[0], said
    for folder in out.glob("buildings*"):
        warnings = json.loads((folder / "summary.json").read_text())["warnings"]
        assert said[0].removeprefix("- warned: ") in warnings
    assert "warned" not in kinematic
