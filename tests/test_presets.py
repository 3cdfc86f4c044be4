"""bridge.sim.presets and the deterministic first placement of bridge.sim.coupling."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from bridge.analysis import encounters as E
from bridge.analysis import runs as A
from bridge.cli import main
from bridge.core.config import ModelConfig, RunConfig, WorldConfig
from bridge.core.errors import ConfigError
from bridge.experiments import presets as XP
from bridge.model.network import init_parameters
from bridge.sim import benchmarks
from bridge.sim import presets as P
from bridge.sim.coupling import make_streams
from bridge.sim.layout import InitialPlacement
from bridge.sim.standalone import kinematic_world


@pytest.mark.parametrize("name", ["alone", "head-on", "three-way"])
def test_placements_are_deterministic(name):
    p = P.get_preset(name)
    a, _ = p.place(ModelConfig(), 0)
    b, _ = p.place(ModelConfig(), 7)
    for x, y in ((a.r, b.r), (a.heading, b.heading), (a.dest, b.dest)):
        np.testing.assert_array_equal(x, y)
    assert a.r.shape == a.heading.shape == a.dest.shape == (p.n, 2)
    np.testing.assert_allclose(np.hypot(*a.heading.T), 1.0)


def test_three_way_paths_cross_at_one_point():
    init, _ = P.get_preset("three-way").place(ModelConfig(), 0)
    # each start -> destination line passes through the centre, heading along it
    for r, h, d in zip(init.r, init.heading, init.dest, strict=True):
        u = (d - r) / np.linalg.norm(d - r)
        np.testing.assert_allclose(u, h, atol=1e-12)
        off = P.CENTRE - r
        assert abs(u[0] * off[1] - u[1] * off[0]) < 1e-9


def test_unknown_preset():
    with pytest.raises(ConfigError, match="known: alone"):
        P.get_preset("nope")


def test_initial_placement_is_used_once():
    init, _ = P.get_preset("head-on").place(ModelConfig(), 0)
    W, b = init_parameters(np.random.default_rng(5), 2)
    cfg = RunConfig(world=WorldConfig(n=2), steps=3, seed=0)
    c = kinematic_world(cfg, initial=InitialPlacement(init.r, init.heading, init.dest, W, b))
    rec = c.step()
    np.testing.assert_array_equal(rec.r, init.r)
    np.testing.assert_array_equal(rec.heading, init.heading)
    np.testing.assert_array_equal(rec.dest, init.dest)
    assert c.admission.initial is None
    c.close()
    # given networks are used as they are (the step above then changed them)
    c = kinematic_world(cfg, initial=InitialPlacement(init.r, init.heading, init.dest, W, b))
    slots = c.population.slots_of(["0", "1"])
    np.testing.assert_array_equal(c.population.W[slots], W)
    c.close()


def test_default_spawn_is_untouched_and_initial_draws_nothing():
    """Without ``initial`` the first admission is the random one (same seed, same run);
    with it, the world stream is not drawn from (later destinations are the seed's)."""
    cfg = RunConfig(world=WorldConfig(n=5, size=2000.0), steps=1, seed=11)
    runs = []
    for _ in range(2):
        c = kinematic_world(cfg)
        runs.append(c.step())
        c.close()
    np.testing.assert_array_equal(runs[0].r, runs[1].r)
    np.testing.assert_array_equal(runs[0].dest, runs[1].dest)
    _, net = make_streams(11)
    W, _ = init_parameters(net, 5)
    c = kinematic_world(cfg)
    np.testing.assert_array_equal(c.population.W[c.population.slots_of(list("01234"))], W)
    c.close()
    init, _ = P.get_preset("three-way").place(ModelConfig(), 0)
    c = kinematic_world(RunConfig(world=WorldConfig(n=3), seed=11), initial=init)
    world, net = make_streams(11)
    assert c.rng_world.bit_generator.state == world.bit_generator.state
    W, _ = init_parameters(net, 3)  # fresh networks: drawn from the network stream
    np.testing.assert_array_equal(c.population.W[c.population.slots_of(["0", "1", "2"])], W)
    c.close()
    with pytest.raises(ValueError, match="3 cars for 2 pending"):
        kinematic_world(RunConfig(world=WorldConfig(n=2)), initial=init)


def test_mirror_network_mirrors_the_motion():
    """A mirrored world (y -> -y) with mirrored networks moves as the exact mirror image,
    learning included: the construction behind head-on-opposite-rules."""
    r = np.array([[0.0, 0.0], [500.0, 60.0]])
    heading = np.array([[1.0, 0.0], [-1.0, 0.0]])
    dest = np.array([[1500.0, 0.0], [-1000.0, 60.0]])
    W, b = init_parameters(np.random.default_rng(3), 2)
    flip = np.array([1.0, -1.0])
    Wm, bm = P.mirror_network(W, b)
    cfg = RunConfig(world=WorldConfig(n=2), steps=250, seed=0)
    a, _ = XP.simulate(cfg, InitialPlacement(r, heading, dest, W, b))
    m, _ = XP.simulate(cfg, InitialPlacement(r * flip, heading * flip, dest * flip, Wm, bm))
    np.testing.assert_allclose(m[["x", "y"]].to_numpy() * flip, a[["x", "y"]], atol=1e-6)
    assert a["y"].abs().max() > 1.0  # the cars did steer sideways
    sa = E.encounters(E.pair_steps(a)).iloc[0]
    sm = E.encounters(E.pair_steps(m)).iloc[0]
    other = {"left": "right", "right": "left", "none": "none"}
    assert (sm["side_a"], sm["side_b"]) == (other[sa["side_a"]], other[sa["side_b"]])


def test_mirror_network_is_an_involution():
    W, b = init_parameters(np.random.default_rng(0), 1)
    W2, b2 = P.mirror_network(*P.mirror_network(W, b))
    np.testing.assert_array_equal(W2, W)
    np.testing.assert_array_equal(b2, b)
    Wm, bm = P.mirror_network(W, b)
    assert np.array_equal(Wm[0, :-1], W[0, :-1]) and np.array_equal(Wm[0, -1], -W[0, -1])


def test_outcome_and_roundabout_detection():
    t = np.arange(0.0, 400.0)
    rows = []
    for k, phase in enumerate((0.0, 2 * np.pi / 3, 4 * np.pi / 3)):
        a = phase + t / 100.0  # counter-clockwise around the centre at radius 300
        r = P.CENTRE + 300.0 * np.stack((np.cos(a), np.sin(a)), 1)
        h = np.stack((-np.sin(a), np.cos(a)), 1)
        rows.append((t, np.full(len(t), str(k)), r, h, 3.0 * h, np.zeros_like(r)))
    cols = [np.concatenate(c) for c in zip(*rows, strict=True)]
    st = A.states_from_arrays(*cols)
    out = XP.outcome("three-way", st)
    assert out["roundabout_like"] is True
    assert all(v > 0 for v in out["swept_deg"].values())
    json.dumps(out)  # reportable as it is


def test_opposite_rule_networks():
    W, b, info = P.opposite_rule_networks(ModelConfig(), 0)
    Wm, bm = P.mirror_network(W[0], b[0])
    np.testing.assert_array_equal(W[1], Wm)
    np.testing.assert_array_equal(b[1], bm)
    assert info["pretrain_offset"] in P.PRETRAIN_OFFSET
    # as before the presets were split from their measurement (the side read in numpy)
    assert info == {"pretrain_offset": 80.0, "pretrain_seed": 1000, "pretrain_steps": 1400}


def test_cli_preset_run(tmp_path):
    out = tmp_path / "alone"
    assert (
        main(["kinematic", "--preset", "alone", "--steps", "30", "--out", str(out), "--quiet"]) == 0
    )
    s = json.loads((out / "summary.json").read_text())
    assert s["preset"]["name"] == "alone" and s["config"]["world"]["n"] == 1
    tr = pd.read_parquet(out / "trace.parquet")
    init, _ = P.get_preset("alone").place(ModelConfig(), 0)
    np.testing.assert_array_equal(tr.loc[tr["step"] == 0, ["x", "y"]].to_numpy(), init.r)
    with pytest.raises(SystemExit) as exit:  # argparse: not one of the choices
        main(["kinematic", "--preset", "nope", "--out", str(tmp_path / "x")])
    assert exit.value.code == 2
    assert main(["analyse", str(out), "--out", str(tmp_path / "an")]) == 0
    m = json.loads((tmp_path / "an" / "metrics.json").read_text())
    assert m["preset_outcome"]["preset"] == "alone"
    assert m["preset_outcome"]["angle_deg_t0"] == pytest.approx(90.0)


def _side_of(states: pd.DataFrame, car: str, other: str) -> str:
    """The passing side by the analysis: the pair's encounter of the closest approach."""
    enc = E.encounters(E.pair_steps(states), 0, int(states["frame"].max()))
    a, b = sorted((car, other))
    e = enc[(enc["a"] == a) & (enc["b"] == b)]
    if e.empty:
        return "none"
    e = e.loc[e["min_distance"].idxmin()]
    return str(e["side_a"] if car == a else e["side_b"])


@pytest.mark.parametrize("seed", [0, 1])
def test_the_pre_training_side_is_the_analysis_side(seed):
    """side_kept (numpy, what the pre-training reads) gives the analysis' passing side on
    the same numbers: head-on pairs offset either way, and every pair of a crowded world."""
    seen = set()
    for offset in (-150.0, -80.0, 0.0, 80.0, 150.0):
        r, heading, dest = P._head_on(offset)
        cfg = RunConfig(world=WorldConfig(n=2, size=P.SIZE), steps=800, seed=seed)
        initial = InitialPlacement(r, heading, dest)
        arrays, _ = P.simulate_arrays(cfg, initial)
        states, _ = XP.simulate(cfg, initial)
        for car, other in (("0", "1"), ("1", "0")):
            side = P.side_kept(arrays, car, other, cfg.world)
            assert side == _side_of(states, car, other), (offset, car)
            seen.add(side)
    assert {"left", "right"} <= seen
    cfg = RunConfig(world=WorldConfig(n=5, size=1500.0), steps=300, seed=seed)
    arrays, _ = P.simulate_arrays(cfg, None)  # the random spawn: pairs meet every which way
    states, _ = XP.simulate(cfg, None)
    for car in "01234":
        for other in "01234".replace(car, ""):
            assert P.side_kept(arrays, car, other, cfg.world) == _side_of(states, car, other)


def test_the_presets_build_worlds_without_the_analysis():
    """bridge.sim.presets builds worlds only: it imports no pandas (the measuring half is
    bridge.experiments.presets)."""
    code = (
        "import sys\n"
        "from bridge.sim import presets\n"
        "presets.opposite_rule_networks.__name__\n"
        "print('pandas' in sys.modules, 'bridge.analysis' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


def test_the_benchmarks_are_presets():
    for name, (description, layout) in benchmarks.layouts(P.CENTRE).items():
        p = P.get_preset(name)
        assert p is P.BENCHMARKS[name] and p.description == description and p.n == len(layout)
        longest = float(np.max(np.hypot(*(layout.dest - layout.r).T)))
        assert p.steps == benchmarks.steps_for(longest)
        placed, info = p.place(ModelConfig(), 3)
        np.testing.assert_array_equal(placed.r, layout.r)
        assert info == {}
