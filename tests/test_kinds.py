"""Kinds of bodies and walls (MODEL.md section 15): the compiled equations against the
torch reference and autograd, whole steps, the one-kind special case, the invariances."""

import dataclasses
import math

import numpy as np
import pytest
import torch
from conftest import random_input

from bridge.core.area import Area
from bridge.core.config import KINDS, ModelConfig, RunConfig, WorldConfig
from bridge.model import equations as E
from bridge.model import invariants
from bridge.model import kernels as K
from bridge.model.learner import StepInput, step_arrays
from bridge.model.neighbours import NeighbourList
from bridge.policies.base import PolicyInput
from bridge.policies.learned import LearnedPolicy

FIELDS = ("W", "b", "h", "v_next", "r_next", "heading_next", "inputs", "loss", "grad_norm")
#: a kind table unlike the car's in every kind (vehicle, person, wall)
TABLE = {
    "vehicle_lambda1": 2e6,
    "vehicle_lambda2": 5e5,
    "vehicle_extent": 100.0,
    "person_lambda1": 8e6,
    "person_lambda2": 1.5e6,
    "wall_lambda1": 3e6,
    "wall_lambda2": 2e6,
    "wall_extent": 15.0,
}
NO_EXTENT = {k: v for k, v in TABLE.items() if not k.endswith("extent")}
SENSED_KIND = np.array([1, 2, 1, 2, 0, 1], np.int8)


def scene(seed=5, n=9, spread=700.0):
    """n learners, 6 sensed bodies of every kind, and walls with particle 0 just past a
    wall's end point and particle 1 near another's middle (numpy StepInput)."""
    s = random_input(n=n, k=len(SENSED_KIND), seed=seed, spread=spread)
    s = StepInput(**{f.name: getattr(s, f.name).numpy() for f in dataclasses.fields(s)[:9]})
    walls = np.array(
        [
            [-50.0, -40.0, spread + 50.0, -40.0],  # below the scene, long
            [spread + 60.0, 0.0, spread + 60.0, spread],  # to its right
            [100.0, 300.0, 400.0, 380.0],  # inside it
            [400.0, 380.0, 400.0, 380.0],  # no length: a point
        ]
    )
    r = s.r.copy()
    r[0] = (90.0, 300.0 - 25.0)  # beyond the end point (100, 300) of wall 2
    r[1] = (250.0, 340.0 + 30.0)  # 30 above wall 2, near its middle
    return dataclasses.replace(s, r=r, sensed_kind=SENSED_KIND.copy(), walls=walls)


def _t(a, grad=False):
    return torch.tensor(np.asarray(a, np.float64), requires_grad=grad)


def _close(a, b, rtol=1e-12):
    """|a - b| <= rtol max(1, |b|), element by element."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    assert a.shape == b.shape
    err = np.abs(a - b) / np.maximum(1.0, np.abs(b))
    assert err.max(initial=0.0) <= rtol, (err.max(), np.unravel_index(err.argmax(), err.shape))


def _assert_steps_close(a, b, tol=1e-10):
    for f in FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        assert np.max(np.abs(x - y) / np.maximum(1.0, np.abs(x))) < tol, f


def _kinds_ref(s, cfg):
    code = np.concatenate((np.zeros(len(s.r), np.int64), s.sensed_kind))
    return invariants.BodyKinds(torch.as_tensor(code), cfg.kind_table, _t(s.walls))


def test_the_wall_code_is_the_wall_kind():
    assert E.WALL == invariants.WALL == KINDS.index("wall") == len(KINDS) - 1


def test_equation_closest_point():
    rng = np.random.default_rng(3)
    walls = rng.uniform(-100, 100, (7, 4))
    walls[3, 2:] = walls[3, :2]  # no length
    p = rng.uniform(-200, 200, (30, 2))
    got = np.array([[E.closest_point(*pi, *w) for w in walls] for pi in p])
    ref = invariants.closest_points(_t(p), _t(walls)).numpy()
    _close(got, ref)
    # independently: the closest point lies on the segment and no sampled point is closer
    ts = np.linspace(0.0, 1.0, 2001)
    for i in (0, 5, 17):
        for w in walls:
            line = w[:2] + ts[:, None] * (w[2:] - w[:2])
            best = np.min(np.linalg.norm(line - p[i], axis=1))
            found = np.linalg.norm(got[i, list(map(tuple, walls)).index(tuple(w))] - p[i])
            assert found <= best + 1e-9


@pytest.mark.parametrize("cutoff", [None, 260.0])
def test_equation_kind_sums_and_their_gradients(cutoff):
    """input_sums_kinds at t and loss_sums_kinds at (rho, u) against invariants.kind_terms
    and autograd of it (each wall's closest point a constant)."""
    s = scene()
    cfg = ModelConfig(cutoff=cutoff, **(NO_EXTENT if cutoff else TABLE))
    n = len(s.r)
    br, bv = np.concatenate((s.r, s.sensed_r)), np.concatenate((s.v, s.sensed_v))
    if cutoff is None:
        nbr, model = K.NeighbourCSR(K._NO_OFFSETS, K._NO_NEIGHBOURS), K.model_of(cfg, False, np.inf)
    else:
        nl = NeighbourList(cutoff, cfg.skin, cfg.eps, cfg.v_max)
        nbr, model = K.NeighbourCSR(*nl.lists(br, bv, n)), K.model_of(cfg, True, cutoff**2)
    bod = K._bodies(br, bv, model.shift)
    kinds = E.kind_arrays(cfg, n, len(s.sensed_r), s.sensed_kind, s.walls, np.float64)
    kref = _kinds_ref(s, cfg)
    got = np.empty((n, 8))
    E.input_sums_kinds(0, n, K.Learners(s.r, s.v, s.heading, s.dest), bod, nbr, model, kinds, got)
    p1, p2 = invariants.kind_terms(_t(s.r), _t(s.v), _t(br), _t(bv), kref, 1e-3, cutoff)
    _close(got[:, 0], p1)
    _close(got[:, 1], p2)
    rng = np.random.default_rng(8)
    rho, u = s.r + rng.normal(0, 1, (n, 2)), rng.normal(0, 0.5, (n, 2))
    E.loss_sums_kinds(0, n, rho, u, bod, nbr, model, kinds, got)
    trho, tu = _t(rho, True), _t(u, True)
    p1, p2 = invariants.kind_terms(trho, tu, _t(br + bv), _t(bv), kref, 1e-3, cutoff)
    _close(got[:, 0], p1.detach())
    _close(got[:, 1], p2.detach())
    g1 = torch.autograd.grad(p1.sum(), trho, retain_graph=True)[0]
    g2rho, g2u = torch.autograd.grad(p2.sum(), (trho, tu))
    _close(got[:, 2:4], g1, rtol=1e-10)
    _close(got[:, 4:6], g2rho, rtol=1e-10)
    _close(got[:, 6:8], g2u, rtol=1e-10)


CASES = {
    "kinds and walls": TABLE,
    "kinds, log1p, clip": TABLE | {"inputs": "log1p", "grad_clip": 1.0},
    "no extent": NO_EXTENT,
    "walls only": {},
    "cut-off": NO_EXTENT | {"cutoff": 300.0},
}


@pytest.mark.parametrize("mode", ["elman", "sync", "settle-3"])
@pytest.mark.parametrize("case", list(CASES))
def test_whole_steps_with_kinds_and_walls_equal_the_reference(mode, case):
    s = scene(seed=20 + len(mode))
    cfg = ModelConfig(recurrence=mode, order=1 if mode != "sync" else 0, **CASES[case])
    nl = None
    if cfg.cutoff is not None:
        nl = NeighbourList(cfg.cutoff, cfg.skin, cfg.eps, cfg.v_max)
    ref = step_arrays(s, dataclasses.replace(cfg, kernel="torch"))
    fast_cfg = dataclasses.replace(cfg, kernel="numba")
    fast = step_arrays(s, fast_cfg, nl, np.arange(15))
    _assert_steps_close(ref, fast)
    # the walls are felt: without them the inputs of particles 0 and 1 differ
    bare = step_arrays(dataclasses.replace(s, walls=None), fast_cfg, nl, np.arange(15))
    assert np.all(np.abs(bare.inputs[:2, 0] - fast.inputs[:2, 0]) > 1.0)


def test_threaded_blocks_give_the_serial_result_bit_for_bit_with_kinds(monkeypatch):
    s = scene(seed=9, n=150, spread=3000.0)  # 3 blocks, the last partial
    cfg = ModelConfig(recurrence="elman", **TABLE)
    serial = step_arrays(s, cfg)
    monkeypatch.setattr(K, "PARALLEL_PAIRS", 0)
    threaded = step_arrays(s, cfg)
    for f in FIELDS:
        assert np.array_equal(getattr(serial, f), getattr(threaded, f)), f


@pytest.mark.parametrize("kernel", ["numba", "torch"])
def test_every_kind_as_the_car_and_no_walls_is_the_one_kind_path(monkeypatch, kernel):
    """The kinds path (taken: a person kind given, in a scene of vehicles only) agrees with
    the paper's one-kind path to 1e-12; kinds given equal to the car's are one kind."""
    s = dataclasses.replace(scene(), walls=None)
    s = dataclasses.replace(s, sensed_kind=np.ones_like(s.sensed_kind))  # vehicles only
    car = ModelConfig(kernel=kernel, inputs="log1p", extent=40.0)
    as_car = dataclasses.replace(car, vehicle_lambda1=car.lambda1, person_extent=car.extent)
    assert car.one_kind and as_car.one_kind
    same = dataclasses.replace(car, person_lambda1=5 * car.lambda1, person_extent=80.0)
    assert not same.one_kind
    calls = []
    real = K.kind_arrays
    monkeypatch.setattr(K, "kind_arrays", lambda *a: calls.append(1) or real(*a))
    one = step_arrays(s, car)
    kinds = step_arrays(s, same)
    assert calls == ([1] if kernel == "numba" else [])
    _assert_steps_close(one, kinds, 1e-12)


def _rotated(s, theta, shift):
    c, sn = math.cos(theta), math.sin(theta)
    rot = np.array([[c, -sn], [sn, c]])

    def pos(a):
        return a @ rot.T + shift

    walls = np.concatenate((pos(s.walls[:, :2]), pos(s.walls[:, 2:])), axis=1)
    return dataclasses.replace(
        s,
        r=pos(s.r),
        v=s.v @ rot.T,
        heading=s.heading @ rot.T,
        dest=pos(s.dest),
        sensed_r=pos(s.sensed_r),
        sensed_v=s.sensed_v @ rot.T,
        walls=walls,
    )


@pytest.mark.parametrize("kernel", ["numba", "torch"])
def test_inputs_are_invariant_under_rotation_translation_and_permutation_within_a_kind(kernel):
    s = scene()
    cfg = ModelConfig(kernel=kernel, **TABLE)
    x = step_arrays(s, cfg).inputs
    moved = step_arrays(_rotated(s, 0.7, np.array([1234.5, -678.9])), cfg).inputs
    _close(moved, x, rtol=1e-11)
    # the sensed bodies permuted within each kind, the walls permuted (and each reversed)
    order = np.array([2, 3, 0, 1, 4, 5])  # vehicles 0 <-> 2, persons 1 <-> 3
    assert np.array_equal(SENSED_KIND[order], SENSED_KIND)
    perm = dataclasses.replace(
        s,
        sensed_r=s.sensed_r[order],
        sensed_v=s.sensed_v[order],
        walls=s.walls[::-1][:, [2, 3, 0, 1]],
    )
    _close(step_arrays(perm, cfg).inputs, x)
    # kinds are labels that matter: a vehicle and a person swapped change the inputs
    swap = dataclasses.replace(s, sensed_kind=SENSED_KIND[[1, 0, 2, 3, 4, 5]])
    assert np.max(np.abs(step_arrays(swap, cfg).inputs[:, :2] - x[:, :2])) > 1e-3


@pytest.mark.parametrize("kernel", ["numba", "torch"])
@pytest.mark.parametrize("d", [30.0, 250.0])
def test_a_long_walls_phi1_and_phi2_at_its_middle_are_lambda_over_d_cubed(kernel, d):
    """One particle at distance d from the middle of a wall 20 000 long, moving at
    (0.3, -0.4): phi1 = lambda1_wall/d^3, phi2 = lambda2_wall 0.4/d^3 (psi2 = -(v.dr)/d^4
    with dr = (0, d))."""
    rng = np.random.default_rng(1)
    W, b = (rng.normal(0, 0.1, shape) for shape in ((1, 26, 28), (1, 26)))
    s = StepInput(
        W=W,
        b=b,
        h=np.zeros((1, 24)),
        r=np.array([[3.0, d]]),
        v=np.array([[0.3, -0.4]]),
        heading=np.array([[0.6, -0.8]]),
        dest=np.array([[500.0, 900.0]]),
        sensed_r=np.zeros((0, 2)),
        sensed_v=np.zeros((0, 2)),
        walls=np.array([[-1e4, 0.0, 1e4, 0.0]]),
    )
    cfg = ModelConfig(kernel=kernel, wall_lambda1=3e6, wall_lambda2=2e6)
    x = step_arrays(s, cfg).inputs
    assert x[0, 0] == pytest.approx(3e6 / d**3, rel=1e-13)
    assert x[0, 1] == pytest.approx(2e6 * 0.4 / d**3, rel=1e-13)


def _policy_input(s):
    n, m = len(s.r), len(s.sensed_r)
    return PolicyInput(
        step=0,
        ids=np.arange(n),
        r=s.r,
        v=s.v,
        heading=s.heading,
        dest=s.dest,
        W=s.W,
        b=s.b,
        h=s.h,
        others_ids=np.arange(n, n + m),
        others_r=s.sensed_r,
        others_v=s.sensed_v,
        others_heading=s.sensed_v,
        others_length=np.full(m, 260.0),
        others_width=np.full(m, 140.0),
        others_kind=s.sensed_kind,
    )


@pytest.mark.parametrize("kernel", ["numba", "torch"])
def test_the_learned_policy_feels_the_worlds_walls_and_the_others_kinds(kernel):
    world = WorldConfig(
        n=9, polygon=((-100.0, -60.0), (900.0, -60.0), (900.0, 800.0), (-100.0, 800.0)),
        obstacles=(((100.0, 300.0), (400.0, 300.0), (250.0, 380.0)),), walls=True,
    )  # fmt: skip
    cfg = ModelConfig(kernel=kernel, **TABLE)
    policy = LearnedPolicy(RunConfig(model=cfg, world=world))
    segments = Area.of(world).segments
    assert np.array_equal(policy.walls, segments) and len(segments) == 7
    s = dataclasses.replace(scene(), walls=segments)
    got = policy.step(_policy_input(s))
    ref = step_arrays(s, dataclasses.replace(cfg, kernel="torch"))
    _close(got.inputs, ref.inputs, rtol=1e-10)
    _close(got.r_next, ref.r_next, rtol=1e-10)
    # no walls without world.walls or obstacles
    assert LearnedPolicy(RunConfig(model=cfg)).walls is None
