"""The encounter presets as SUMO scenarios (``bridge.preset``): the same runs as
``bridge kinematic --preset NAME``, and their bad inputs."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bridge.cli import main
from bridge.core.config import ModelConfig
from bridge.sim import presets as P
from bridge.sumo.scenario import load_scenario, resolve

ROOT = Path(__file__).resolve().parents[1]
STEPS = 300
# pre-trained networks, which no per-vehicle param gives: this scenario keeps bridge.preset;
# the others give each vehicle's bridge.start, heading and goals
BY_PRESET = {"head-on-opposite-rules"}


def scenario(name: str) -> Path:
    return ROOT / "scenarios" / f"{name}.sumocfg"


def copy_preset(tmp_path: Path, name: str) -> Path:
    """The preset's scenario with its net in a scratch tree of the same layout."""
    (tmp_path / "scenarios").mkdir()
    (tmp_path / "nets").mkdir()
    for f in (ROOT / "scenarios").glob(f"{name}.*"):
        (tmp_path / "scenarios" / f.name).write_bytes(f.read_bytes())
    net = ROOT / "nets" / "polygon.net.xml"
    (tmp_path / "nets" / net.name).write_bytes(net.read_bytes())
    return tmp_path / "scenarios" / f"{name}.sumocfg"


def edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, (old, path)
    path.write_text(text.replace(old, new))


@pytest.mark.parametrize("name", list(P.PRESETS))
def test_scenario_resolves_to_the_presets_placement(name):
    run = resolve(load_scenario(scenario(name)))
    p = P.get_preset(name)
    init, info = p.place(ModelConfig(), 0)
    assert run.config.world.n == p.n and run.config.steps == p.steps
    assert run.config.world.vertices == p.world().vertices  # the 5000-unit square, 1:1
    w, k = run.config.world, p.config().world
    assert (w.car_length, w.car_width, w.arrival_radius) == (
        k.car_length,
        k.car_width,
        k.arrival_radius,
    )
    assert run.config.model == ModelConfig()  # the kinematic CLI's defaults
    for f in ("r", "heading", "dest", "W", "b"):
        a, b = getattr(run.initial, f), getattr(init, f)
        assert (a is None and b is None) or np.array_equal(a, b), f
    if name in BY_PRESET:
        assert run.preset == {"name": name, **info}
    else:
        assert run.preset is None and run.initial.plain  # the paper's redraw after the goal


@pytest.mark.parametrize("name", list(P.PRESETS))
def test_sumo_preset_run_equals_the_kinematic_preset(tmp_path, name):
    """Same trajectories over 300 steps (measured: <= 4.2e-12 relative, spawn exact).

    Over the presets' full lengths the difference stays ~1e-12 until the encounter
    (three-way ~step 370, head-on ~950), where the faithful model amplifies it to O(1)
    as it amplifies a 1e-15 perturbation of the kinematic run against itself.
    """
    s_out, k_out = tmp_path / "sumo", tmp_path / "kin"
    steps = str(STEPS)
    assert main(["run", str(scenario(name)), "--steps", steps, "--quiet", "--out", str(s_out)]) == 0
    assert (
        main(["kinematic", "--preset", name, "--steps", steps, "--quiet", "--out", str(k_out)]) == 0
    )
    a = pd.read_parquet(s_out / "trace.parquet")
    b = pd.read_parquet(k_out / "trace.parquet")
    n = P.get_preset(name).n
    assert len(a) == len(b) == STEPS * n
    assert (a["step"].to_numpy() == b["step"].to_numpy()).all()
    assert (a["id"].to_numpy() == b["id"].to_numpy()).all()
    cols = ["x", "y", "vx", "vy"]
    rel = np.abs(a[cols].to_numpy() - b[cols].to_numpy()) / np.maximum(
        np.abs(b[cols].to_numpy()), 1.0
    )
    assert rel.max() < 1e-6, rel.max()
    assert rel[a["step"].to_numpy() == 0].max() < 1e-12  # the spawn: the preset's positions
    assert np.array_equal(a[["dest_x", "dest_y"]].to_numpy(), b[["dest_x", "dest_y"]].to_numpy())
    s = json.loads((s_out / "summary.json").read_text())
    k = json.loads((k_out / "summary.json").read_text())
    if name in BY_PRESET:  # the same pre-training offset and seed
        assert s["preset"] == k["preset"]
    assert s["config"]["model"] == k["config"]["model"]
    assert s["config"]["seed"] == k["config"]["seed"]


def test_preset_needs_as_many_learners_as_cars(tmp_path, capsys):
    cfg = copy_preset(tmp_path, "head-on-opposite-rules")
    rou = cfg.parent / "head-on-opposite-rules.rou.xml"
    edit(
        rou,
        '<vehicle id="1"',
        '<vehicle id="2" type="autonomous" route="depot" depart="0" '
        'departSpeed="0" departPos="free"/>\n    <vehicle id="1"',
    )
    out = tmp_path / "out"
    assert main(["run", str(cfg), "--steps", "2", "--quiet", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bridge.preset" in err[0] and "has 2 cars" in err[0]
    assert "3 learning vehicles" in err[0] and not out.exists()


def test_unknown_preset_and_a_world_too_small(tmp_path, capsys):
    cfg = copy_preset(tmp_path, "head-on-opposite-rules")
    out = tmp_path / "out"
    assert main(["run", str(cfg), "--set", "preset=nope", "--quiet", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown preset 'nope'" in err[0] and not out.exists()
    # 50 m square = 2500 units: the preset's positions lie outside (checked for the
    # per-vehicle starts, before any pre-training)
    (tmp_path / "alone").mkdir()
    cfg = copy_preset(tmp_path / "alone", "alone")
    edit(
        cfg.parent / "alone.add.xml",
        'shape="0,0 100,0 100,100 0,100"',
        'shape="0,0 50,0 50,50 0,50"',
    )
    assert main(["run", str(cfg), "--quiet", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and not out.exists()
    assert "alone.rou.xml: vehicle '0': bridge.start point (1750, 2500) lies outside" in err[0]


@pytest.mark.parametrize("name", list(P.PRESETS))
def test_the_preset_scenario_files_in_the_standalone_world_equal_the_preset(tmp_path, name):
    """``bridge kinematic --scenario scenarios/NAME.sumocfg`` is ``--preset NAME`` bit for
    bit: the per-vehicle layouts (or bridge.preset) and the vType's model params give the
    same run, and the sumocfg's <end> gives the preset's length."""
    s_out, k_out = tmp_path / "scenario", tmp_path / "preset"
    assert (
        main(["kinematic", "--scenario", str(scenario(name)), "--quiet", "--out", str(s_out)]) == 0
    )
    assert (
        main(
            [
                "kinematic",
                "--preset",
                name,
                "--steps",
                str(P.get_preset(name).steps),
                "--quiet",
                "--out",
                str(k_out),
            ]
        )
        == 0
    )
    a = pd.read_parquet(s_out / "trace.parquet")
    b = pd.read_parquet(k_out / "trace.parquet")
    assert len(a) == P.get_preset(name).steps * P.get_preset(name).n
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    s = json.loads((s_out / "summary.json").read_text())
    k = json.loads((k_out / "summary.json").read_text())
    assert s["config"]["model"] == k["config"]["model"]
    assert s["config"]["seed"] == k["config"]["seed"] == 0
    assert s["scenario"] == str(scenario(name))


def test_one_scenario_file_serves_both_backends_with_goal_lists(tmp_path):
    """A goal list driven with ``next`` and a ``leave``: bridge run and bridge kinematic
    --scenario of the same files give the same trajectories and destinations."""
    cfg = copy_preset(tmp_path, "head-on")
    rou = cfg.parent / "head-on.rou.xml"
    text = rou.read_text().replace('value="4000.0,2500.0"', 'value="2200.0,2500.0 2200.0,2600.0"')
    text = text.replace('value="1000.0,2500.0"', 'value="2800.0,2500.0"')
    text = text.replace('value="redraw"', 'value="next"', 1)  # vehicle 0 patrols
    rou.write_text(text.replace('value="redraw"', 'value="leave"', 1))  # vehicle 1 leaves
    s_out, k_out = tmp_path / "sumo", tmp_path / "kin"
    steps = ["--steps", "700", "--quiet"]
    assert main(["run", str(cfg), *steps, "--out", str(s_out)]) == 0
    assert main(["kinematic", "--scenario", str(cfg), *steps, "--out", str(k_out)]) == 0
    a = pd.read_parquet(s_out / "trace.parquet")
    b = pd.read_parquet(k_out / "trace.parquet")
    assert (a["id"].to_numpy() == b["id"].to_numpy()).all() and len(a) == len(b)
    # vehicle 0 reached its first goal and turned to the second (the list, in order)
    goals0 = b.loc[b["id"] == "0", ["dest_x", "dest_y"]].drop_duplicates().to_numpy().tolist()
    assert goals0[:2] == [[2200.0, 2500.0], [2200.0, 2600.0]]
    # vehicle 1 reached its only goal and left (in SUMO: removed), in both the same step
    left = [(t["id"] == "1").sum() for t in (a, b)]
    assert left[0] == left[1] < 700
    assert np.array_equal(a[["dest_x", "dest_y"]].to_numpy(), b[["dest_x", "dest_y"]].to_numpy())
    cols = ["x", "y", "vx", "vy"]
    rel = np.abs(a[cols].to_numpy() - b[cols].to_numpy()) / np.maximum(
        np.abs(b[cols].to_numpy()), 1.0
    )
    assert rel.max() < 1e-6, rel.max()


@pytest.mark.parametrize("name", ["circle-12", "cross-2x5"])
def test_the_benchmark_scenario_files_in_the_standalone_world_equal_the_preset(tmp_path, name):
    """The benchmarks' scenario files (bridge.preset, leave on arrival) likewise."""
    runs = {}
    for how in ("--scenario", "--preset"):
        what = str(scenario(name)) if how == "--scenario" else name
        out = tmp_path / how.strip("-")
        assert main(["kinematic", how, what, "--steps", "500", "--quiet", "--out", str(out)]) == 0
        runs[how] = pd.read_parquet(out / "trace.parquet")
    assert len(runs["--preset"]) == 500 * P.get_preset(name).n
    pd.testing.assert_frame_equal(runs["--scenario"], runs["--preset"], check_exact=True)
