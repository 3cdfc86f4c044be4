"""Policies in the loop: paired worlds, ORCA against straight on the encounters, mixed
groups, determinism and resume per policy, bad input, variants."""

import dataclasses
import json
import math

import numpy as np
import pyarrow.parquet as pq
import pytest

from bridge.cli import main
from bridge.core.config import ModelConfig, PolicyConfig, RunConfig, WorldConfig
from bridge.core.errors import ConfigError
from bridge.core.variants import get_variant
from bridge.core.world import Polygon, SpawnGrid, draw_heading, draw_spawn
from bridge.model.contacts import rectangles_overlap
from bridge.model.metrics import RunMetrics
from bridge.policies import registry as P
from bridge.policies.base import CRUISE, TOP_SPEED, PolicyInput
from bridge.policies.learned import LearnedPolicy
from bridge.sim.coupling import Coupling, make_streams
from bridge.sim.presets import BENCHMARKS, get_preset
from bridge.sim.standalone import kinematic_world

BASELINES = [
    "straight",
    "orca",
    pytest.param("collision-free-speed", marks=pytest.mark.pedestrians),
]


def first_record(policy: str, seed: int, n: int = 12):
    cfg = RunConfig(world=WorldConfig(n=n, size=3000), seed=seed, policy=PolicyConfig(policy))
    c = kinematic_world(cfg)
    rec = c.step()
    c.close()
    return rec


@pytest.mark.parametrize("name", ["learned", *BASELINES])
@pytest.mark.parametrize("seed", [0, 7])
def test_the_world_stream_does_not_depend_on_the_policy(seed, name):
    # expectation drawn here from the world stream, as MODEL.md's spawn says
    world, _ = make_streams(seed)
    poly = Polygon.from_points(WorldConfig(size=3000).vertices)
    grid = SpawnGrid(np.zeros((0, 2)), 260.0)
    want_r, want_h, want_d = [], [], []
    for _ in range(12):
        want_r.append(draw_spawn(poly, world, grid))
        want_h.append(draw_heading(world))
        want_d.append(poly.sample(world))
    rec = first_record(name, seed)
    np.testing.assert_array_equal(rec.r, np.array(want_r))
    np.testing.assert_array_equal(rec.heading, np.array(want_h))
    np.testing.assert_array_equal(rec.dest, np.array(want_d))


def encounter(name: str, policy: str, steps: int) -> RunMetrics:
    p = get_preset(name)
    layout, _ = p.place(ModelConfig(), 0)
    cfg = RunConfig(world=p.world(), steps=steps, policy=PolicyConfig(policy))
    c = kinematic_world(cfg, initial=layout)
    c.run(steps)
    c.close()
    return c.metrics


@pytest.mark.parametrize("name, steps", [("head-on", 1500), ("three-way", 1500)])
def test_orca_never_overlaps_where_straight_does(name, steps):
    orca = encounter(name, "orca", steps).collisions
    straight = encounter(name, "straight", steps).collisions
    assert straight.events >= 1 and straight.pair_steps > 50
    assert orca.events == 0 and orca.pair_steps == 0
    # covering discs of radius 147.6 never overlap: centres at least about two radii apart
    assert orca.min_distance > 2 * 147.6 - 5.0
    assert straight.min_distance < 140.0


def test_straight_heads_at_its_destination_at_cruising_speed():
    c = kinematic_world(
        RunConfig(world=WorldConfig(n=5, size=3000), seed=3, policy=PolicyConfig("straight"))
    )
    c.step()
    rec = c.step()
    c.close()
    to = rec.dest - rec.r
    want = to / np.hypot(*to.T)[:, None] * CRUISE
    np.testing.assert_allclose(rec.v_next, want, rtol=1e-12)
    np.testing.assert_allclose(rec.r_next, rec.r + want, rtol=1e-12)  # explicit Euler
    np.testing.assert_allclose(rec.heading_next, want / CRUISE, rtol=1e-12)


def test_cruise_is_the_minimum_of_phi0_alone():
    s = np.linspace(0.3, 0.8, 200001)
    phi0 = -s + 1.0 / np.sqrt(1.0 - s * s)  # moving straight at the destination
    assert abs(s[np.argmin(phi0)] - CRUISE) < 1e-5
    assert abs(TOP_SPEED - 1 / (1 + math.exp(-math.sqrt(2)))) < 1e-15


def test_orca_defaults_are_derived_from_the_car():
    spec = P.get_spec("orca")
    v = spec.resolve(RunConfig(), {}, "test")
    assert abs(v["orca.radius"] - 0.5 * math.sqrt(260**2 + 140**2)) < 1e-12  # 147.65
    assert abs(v["orca.max_speed"] - 0.8044) < 1e-4 and abs(v["orca.speed"] - 0.5636) < 1e-4
    v = spec.resolve(RunConfig(world=WorldConfig(car_length=300, car_width=400)), {}, "t")
    assert v["orca.radius"] == 250.0


def test_mixed_groups_sense_each_other():
    """Half learned, half ORCA: each group's inputs see the other group's bodies."""
    cfg = RunConfig(world=WorldConfig(n=6, size=1500), seed=2)
    c = kinematic_world(cfg)  # reference: all learned
    ref = c.step()
    c.close()
    backend_ids = [str(i) for i in range(6)]
    from bridge.sim.backend import KinematicBackend

    kinds = {i: ("orca" if int(i) % 2 else "learned") for i in backend_ids}
    b = KinematicBackend(backend_ids, 260.0, 140.0)
    c = Coupling(b, cfg, assign=lambda ids: [kinds[i] for i in ids])
    rec = c.step()
    c.close()
    learned = np.array([int(i) % 2 == 0 for i in rec.ids])
    # the learners' phi1 sums over all six bodies as in the all-learned world (to round-off:
    # the others come in another order)
    np.testing.assert_allclose(rec.inputs[learned], ref.inputs[learned], rtol=1e-13, atol=0)
    assert np.isnan(rec.inputs[~learned]).all() and np.isfinite(rec.loss[learned]).all()
    assert not np.allclose(rec.v_next[~learned], ref.v_next[~learned])


def same_table(a, b, name) -> bool:
    """Equal values, NaN where the other has NaN (a baseline's phi and loss columns)."""
    return pq.read_table(a / name).to_pandas().equals(pq.read_table(b / name).to_pandas())


def run_cli(args):
    return main(["kinematic", "--n", "6", "--size", "1500", "--quiet", *args])


@pytest.mark.parametrize(
    "name, extra", [("straight", []), ("orca", []), ("orca", ["--set", "orca.perturb=0.01"])]
)
def test_same_seed_same_trace_and_resume_is_exact(tmp_path, name, extra):
    full, part, again = tmp_path / "full", tmp_path / "part", tmp_path / "again"
    common = ["--policy", name, "--seed", "4", "--evaluate", *extra]
    assert run_cli([*common, "--steps", "60", "--out", str(full)]) == 0
    assert run_cli([*common, "--steps", "60", "--out", str(again)]) == 0
    assert same_table(full, again, "trace.parquet")
    assert run_cli([*common, "--steps", "30", "--out", str(part)]) == 0
    assert (
        main(["kinematic", "--resume", str(part / "checkpoint-30.npz"), "--steps", "60", "--quiet"])
        == 0
    )
    assert same_table(full, part, "trace.parquet") and same_table(full, part, "fcd.parquet")
    a = json.loads((full / "summary.json").read_text())["metrics"]
    b = json.loads((part / "summary.json").read_text())["metrics"]
    assert a == b and "deadlock_events" in a


@pytest.mark.pedestrians
@pytest.mark.parametrize("name", ["social-force", "anticipation-velocity"])
def test_jupedsim_runs_are_deterministic(tmp_path, name):
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        assert run_cli(["--policy", name, "--steps", "40", "--seed", "3", "--out", str(d)]) == 0
    assert same_table(a, b, "trace.parquet")
    t = pq.read_table(a / "trace.parquet").to_pandas()
    assert np.hypot(t["vx"], t["vy"]).iloc[-6:].min() > 0.01  # they do move (from rest)


@pytest.mark.pedestrians
def test_jupedsim_refuses_resume_in_one_line(tmp_path, capsys):
    out = tmp_path / "j"
    assert run_cli(["--policy", "social-force", "--steps", "5", "--out", str(out)]) == 0
    code = main(["kinematic", "--resume", str(out / "checkpoint-5.npz"), "--steps", "9", "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "social-force cannot be resumed" in err[0]


def test_unknown_policy_lists_the_valid_names(tmp_path, capsys):
    assert run_cli(["--policy", "orcaa", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "unknown policy 'orcaa'" in err and all(n in err for n in P.POLICIES)
    assert "Traceback" not in err and not (tmp_path / "x").exists()


@pytest.mark.parametrize(
    "item, words",
    [
        ("orca.time_horizont=5", "unknown policy parameter 'orca.time_horizont'"),
        ("orca.time_horizon=soon", "orca.time_horizon must be a number"),
        ("orca.max_neighbours=2.5", "orca.max_neighbours must be an integer"),
    ],
)
def test_bad_policy_parameter_names_it(tmp_path, capsys, item, words):
    assert run_cli(["--policy", "orca", "--set", item, "--out", str(tmp_path / "x")]) == 2
    assert words in capsys.readouterr().err


def test_a_missing_library_is_one_line_naming_the_package(tmp_path, capsys, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "pyrvo", None)  # import pyrvo raises ImportError
    monkeypatch.delitem(sys.modules, "bridge.policies.orca", raising=False)
    assert run_cli(["--policy", "orca", "--steps", "3", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "needs the package pyrvo" in err[0]


def test_a_missing_extra_is_one_line_naming_it(tmp_path, capsys, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "jupedsim", None)
    monkeypatch.delitem(sys.modules, "bridge.policies.pedestrian", raising=False)
    assert run_cli(["--policy", "social-force", "--steps", "3", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install -e '.[pedestrians]'" in err[0]


def test_the_stabilised_variant_is_the_pinned_option_set(tmp_path):
    m = get_variant("stabilised").apply(ModelConfig())
    assert (m.inputs, m.grad_clip, m.lambda1, m.lambda2) == ("log1p", 1.0, 3e7, 3e7)
    with pytest.raises(ConfigError, match="contradicts --variant stabilised"):
        get_variant("stabilised").apply(ModelConfig(), {"lambda1": 1e6 + 1})
    with pytest.raises(ConfigError, match="unknown variant"):
        get_variant("stable")
    a, b = tmp_path / "a", tmp_path / "b"
    assert run_cli(["--variant", "stabilised", "--steps", "20", "--out", str(a)]) == 0
    assert (
        run_cli(
            [
                "--inputs",
                "log1p",
                "--grad-clip",
                "1",
                "--lambda1",
                "3e7",
                "--lambda2",
                "3e7",
                "--steps",
                "20",
                "--out",
                str(b),
            ]
        )
        == 0
    )
    assert same_table(a, b, "trace.parquet")


def test_policy_config_is_validated():
    with pytest.raises(ConfigError, match="unknown policy"):
        P.policy_config("rvo")
    with pytest.raises(ConfigError, match="orca.radius must be a number > 0"):
        P.policy_config("orca", (("orca.radius", -1.0),))
    with pytest.raises(ConfigError, match="unknown policy"):  # a config made in code
        P.build(RunConfig(policy=PolicyConfig("rvo")))


def test_circle_benchmarks_are_rvo2_circles():
    for name, n, radius in (("circle-12", 12, 1500.0), ("circle-24", 24, 2500.0)):
        layout, _ = BENCHMARKS[name].place(ModelConfig(), 0)
        c = np.array([2500.0, 2500.0])
        assert len(layout) == n and set(layout.on_arrival) == {"leave"}
        np.testing.assert_allclose(np.hypot(*(layout.r - c).T), radius)
        np.testing.assert_allclose(layout.dest, 2 * c - layout.r, atol=1e-9)  # antipodes
        ok = rectangles_overlap(
            layout.r[:-1], layout.heading[:-1], 260, 140, layout.r[1:], layout.heading[1:], 260, 140
        )
        assert not ok.any()


@pytest.mark.parametrize("cutoff", [None, 1500.0])
def test_the_learned_policy_is_the_compiled_step_bit_for_bit(cutoff):
    """LearnedPolicy calls the compiled kernel without a StepInput and a StepOutput between:
    its outputs are learner.step_arrays' on the same arrays, bit for bit, sensed bodies and
    the cut-off's neighbour list included."""
    from bridge.model.learner import StepInput, step_arrays
    from bridge.model.neighbours import NeighbourList
    from bridge.model.network import init_parameters

    rng = np.random.default_rng(3)
    n, m = 6, 3
    W, b = init_parameters(rng, n)
    h = rng.normal(size=(n, 24))
    r, dest, sr = (rng.uniform(0.0, 3000.0, (k, 2)) for k in (n, n, m))
    v, sv = rng.normal(size=(n, 2)) * 0.3, rng.normal(size=(m, 2)) * 0.3
    heading = v / np.hypot(*v.T)[:, None]
    model = ModelConfig(cutoff=cutoff)
    pol = LearnedPolicy(RunConfig(model=model))
    assert pol.compiled
    ids = np.array([f"l{i}" for i in range(n)], dtype=object)
    others = np.array([f"s{i}" for i in range(m)], dtype=object)
    inp = PolicyInput(
        0,
        ids,
        r,
        v,
        heading,
        dest,
        W,
        b,
        h,
        others,
        sr,
        sv,
        np.ones((m, 2)) / 2**0.5,
        np.full(m, 260.0),
        np.full(m, 130.0),
    )
    out = pol.step(inp)
    nl = None if cutoff is None else NeighbourList(cutoff, model.skin, model.eps, model.v_max)
    key = None if cutoff is None else np.concatenate((ids, others))
    ref = step_arrays(StepInput(W, b, h, r, v, heading, dest, sr, sv), model, nl, key)
    for name in ("r_next", "v_next", "heading_next", "inputs", "loss", "W", "b", "h", "grad_norm"):
        a, e = getattr(out, name), getattr(ref, name)
        assert a.shape == e.shape and a.tobytes() == e.tobytes(), name
    nl = None if cutoff is None else NeighbourList(cutoff, model.skin, model.eps, model.v_max)
    alone = step_arrays(StepInput(W, b, h, r, v, heading, dest, sr[:0], sv[:0]), model, nl, ids)
    assert not np.array_equal(alone.inputs, out.inputs)  # the sensed bodies count


def _orca_past_a_parked_body(offset: float) -> float:
    """ORCA's largest lateral speed while one car drives along x past a stationary
    260 x 140 body whose centre is ``offset`` beside its line."""
    orca = P.build(dataclasses.replace(RunConfig(), policy=PolicyConfig("orca")))
    assert orca.perturb == 0.0
    r, v = np.array([[0.0, 0.0]]), np.array([[orca.speed, 0.0]])
    dest = np.array([[4000.0, 0.0]])
    lateral = 0.0
    for step in range(0, 3000, 100):  # the car at x = step * speed (straight, as expected)
        x = step * orca.speed
        inp = PolicyInput(
            step, np.array(["car"], dtype=object), r + [[x, 0.0]], v, np.array([[1.0, 0.0]]),
            dest, *(np.zeros((1, 0)),) * 3, np.array(["parked"], dtype=object),
            np.array([[1500.0, offset]]), np.zeros((1, 2)), np.array([[1.0, 0.0]]),
            np.array([260.0]), np.array([140.0]),
        )  # fmt: skip
        lateral = max(lateral, abs(float(orca.velocities(inp)[0, 1])))
    return lateral


def test_orca_gives_a_sensed_body_the_disc_of_its_own_size():
    """A sensed 260 x 140 body is a disc of radius hypot(260, 140) / 2 = 147.6 to ORCA: a
    car (radius 147.6) passing 310 beside its centre (more than 295.3, the two radii) keeps
    its line; at 280 (less) it swerves. (A radius of hypot(260, 260) / 2 = 183.8 would make
    it swerve at 310 too.)"""
    assert _orca_past_a_parked_body(310.0) == 0.0
    assert _orca_past_a_parked_body(280.0) > 1e-3


def test_a_missing_extra_leaves_no_output(tmp_path, capsys, monkeypatch):
    """The policies a run names are built before it writes anything: a missing library
    is one line and no half-written folder."""
    import sys

    monkeypatch.setitem(sys.modules, "jupedsim", None)
    monkeypatch.delitem(sys.modules, "bridge.policies.pedestrian", raising=False)
    out = tmp_path / "x"
    assert run_cli(["--policy", "social-force", "--steps", "3", "--out", str(out)]) == 2
    assert not out.exists()


def test_policy_lengths_follow_the_car_and_keep_the_paper_s_values_for_its_car():
    """Policy lengths given in the paper's units meant other things for another car: in
    a city (a 26-unit car: 0.2 m a unit) JuPedSim's frame of 500 units per metre made its
    agents 0.026 m pedestrians and ORCA looked 2000 units (400 m) around. Both now follow
    the car: 500 and 2000 for the paper's 260-unit car (its runs keep their bits), 50 and
    200 for the 26-unit one."""
    from bridge.core.config import ModelConfig, RunConfig, WorldConfig
    from bridge.policies import registry

    params = {p.key: p for p in registry.ORCA_PARAMS + registry.JPS_PARAMS}
    for length, scale, reach in ((260.0, 500.0, 2000.0), (26.0, 50.0, 200.0)):
        c = RunConfig(ModelConfig(), WorldConfig(car_length=length, car_width=length * 14 / 26))
        assert params["jps.scale"].default(c) == pytest.approx(scale, rel=1e-12)
        assert params["orca.neighbour_distance"].default(c) == pytest.approx(reach, rel=1e-12)
        assert params["jps.radius"].default(c) / params["jps.scale"].default(c) == pytest.approx(
            0.26
        )
    paper = RunConfig(ModelConfig(), WorldConfig())
    assert params["jps.scale"].default(paper) == 500.0  # exactly: the paper's bits
    assert params["orca.neighbour_distance"].default(paper) == 2000.0


@pytest.mark.pedestrians
def test_a_body_outside_jupedsim_s_area_is_a_failed_policy_step():
    """A body outside JuPedSim's walkable area (in SUMO: pushed off by JuPedSim's social
    forces, or a learner SUMO drove along a lane) was a usage error mid-run: exit 2, no
    summary. It is a failed policy step, as JuPedSim's other refusals: the run ends as
    diverged with its outputs."""
    from bridge.core.errors import PolicyFailed

    jps = P.build(dataclasses.replace(RunConfig(), policy=PolicyConfig("social-force")))
    far = 3 * 5000.0  # the walkable box: the 5000 square grown by its size on every side
    none = np.zeros((0, 2))
    inp = PolicyInput(
        7, np.array(["car"], dtype=object), np.array([[far, 2500.0]]), np.zeros((1, 2)),
        np.array([[1.0, 0.0]]), np.array([[2500.0, 2500.0]]), *(np.zeros((1, 0)),) * 3,
        np.array([], dtype=object), none, none, none, np.zeros(0), np.zeros(0),
    )  # fmt: skip
    with pytest.raises(PolicyFailed, match="failed at step 7: body car left JuPedSim's"):
        jps.step(inp)


def _two_bodies(lengths, widths):
    """Two of a policy's bodies 2000 apart, at rest, heading at each other's place."""
    none = np.zeros((0, 2))
    return PolicyInput(
        0, np.array(["a", "b"], dtype=object), np.array([[1000.0, 2500.0], [3000.0, 2500.0]]),
        np.zeros((2, 2)), np.array([[1.0, 0.0], [-1.0, 0.0]]),
        np.array([[3000.0, 2500.0], [1000.0, 2500.0]]), *(np.zeros((2, 0)),) * 3,
        np.array([], dtype=object), none, none, none, np.zeros(0), np.zeros(0),
        length=None if lengths is None else np.array(lengths),
        width=None if widths is None else np.array(widths),
    )  # fmt: skip


def test_orca_gives_each_of_its_bodies_the_disc_of_its_own_size():
    """A scenario's learning vTypes may differ in size (cars and bicycles, say), but every
    ORCA body had the disc of the run's car. ``orca.radius`` is now the run's car's and a
    body of another size gets it scaled by its own diagonal: a 130 x 70 body half of
    147.6; the car's own size keeps the parameter itself (its bits)."""
    orca = P.build(dataclasses.replace(RunConfig(), policy=PolicyConfig("orca")))
    car = 0.5 * math.hypot(260.0, 140.0)
    sim = orca.simulator(_two_bodies([260.0, 130.0], [140.0, 70.0]))
    plain = orca.simulator(_two_bodies(None, None))
    # RVO2 keeps float32: the car's own size gets the very default (no set_agent_radius)
    assert sim.get_agent_radius(0) == plain.get_agent_radius(0) == plain.get_agent_radius(1)
    assert orca.radius == car and sim.get_agent_radius(0) == pytest.approx(car, rel=1e-6)
    assert sim.get_agent_radius(1) == pytest.approx(car / 2, rel=1e-6)


@pytest.mark.pedestrians
def test_jupedsim_gives_each_of_its_bodies_a_radius_of_its_own_length():
    """As ORCA's discs: ``jps.radius`` is the run's car's (half its length), a body of
    another length gets it scaled (a 130-unit body: 65 units, 0.13 m at 500 a metre)."""
    jps = P.build(dataclasses.replace(RunConfig(), policy=PolicyConfig("collision-free-speed")))
    jps.step(_two_bodies([260.0, 130.0], [140.0, 70.0]))
    radii = [jps.sim.agent(jps.agents[i]).model.radius for i in ("a", "b")]
    assert radii == pytest.approx([0.26, 0.13])
