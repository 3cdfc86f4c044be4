"""The compiled kernel against the torch/autograd reference (the oracle)."""

import dataclasses

import numpy as np
import pytest
import torch
from conftest import random_input

from bridge import RunConfig, WorldConfig, kinematic_world
from bridge.core.config import ModelConfig
from bridge.core.variants import VARIANTS
from bridge.model import invariants
from bridge.model.learner import StepInput, bodies, network_velocity, step_arrays
from bridge.model.network import transform_inputs

FIELDS = ("W", "b", "h", "v_next", "r_next", "heading_next", "inputs", "loss", "grad_norm")


def as_numpy(s):
    return s.map_arrays(lambda a: a.numpy())


def assert_close(a, b, tol=1e-10):
    for f in FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        scale = np.maximum(1.0, np.abs(x))
        assert np.max(np.abs(x - y) / scale) < tol, f


@pytest.mark.parametrize("mode", ["elman", "sync", "settle-1", "settle-2", "settle-4"])
@pytest.mark.parametrize("order", [0, 1])
@pytest.mark.parametrize("stabilised", [False, True])
def test_numba_equals_autograd_reference(mode, order, stabilised):
    extra = {}
    if stabilised:
        extra = {"inputs": "log1p", "grad_clip": 1.0, "lambda1": 3e7, "lambda2": 3e7}
    seed = 10 * len(mode) + order
    s = as_numpy(random_input(n=9, k=4, seed=seed, spread=500))
    ref = step_arrays(s, ModelConfig(recurrence=mode, order=order, kernel="torch", **extra))
    fast = step_arrays(s, ModelConfig(recurrence=mode, order=order, kernel="numba", **extra))
    assert_close(ref, fast)


OPTIONS = {
    "speed-floor-0": {"speed_floor": 0.0},
    "speed-floor-0.2": {"speed_floor": 0.2},
    "extent-150": {"extent": 150.0},
    "grad-steps-3": {"grad_steps": 3},
    "all, stabilised": {
        "speed_floor": 0.0,
        "extent": 260.0,
        "grad_steps": 2,
        "inputs": "log1p",
        "grad_clip": 1.0,
        "lambda1": 3e7,
        "lambda2": 3e7,
    },
    "the safe variant": dict(VARIANTS["safe"].options),
}


@pytest.mark.parametrize("mode", ["elman", "sync", "settle-3"])
@pytest.mark.parametrize("options", list(OPTIONS))
def test_numba_equals_autograd_reference_with_the_study_options(mode, options):
    """Every option a variant may set, in the compiled step as in the reference; one of the
    pairs sits inside the 150/260 extent (its gap clamped to the floor)."""
    s = as_numpy(random_input(n=9, k=4, seed=60 + len(mode), spread=1500))
    s.r[1] = s.r[0] + [100.0, 40.0]
    extra = OPTIONS[options]
    ref = step_arrays(s, ModelConfig(recurrence=mode, kernel="torch", **extra))
    fast = step_arrays(s, ModelConfig(recurrence=mode, kernel="numba", **extra))
    assert_close(ref, fast)


@pytest.mark.parametrize("kernel", ["numba", "torch"])
def test_more_gradient_steps_descend_further_and_report_the_first_pass(kernel):
    """With a small eta each gradient step lowers every particle's loss at the same inputs;
    the reported loss and gradient norm stay those of the parameters at t."""
    s = as_numpy(random_input(n=6, k=2, seed=61, spread=900))
    outs = {k: step_arrays(s, ModelConfig(kernel=kernel, eta=1e-3, grad_steps=k)) for k in (1, 3)}

    def loss_at(W, b):
        ts = s.map_arrays(torch.as_tensor)
        ts = dataclasses.replace(ts, W=torch.as_tensor(W), b=torch.as_tensor(b))
        cfg = ModelConfig()
        br, bv = bodies(ts)
        x = invariants.activation_invariants(ts.r, ts.v, ts.dest, br, bv, 1e6, 1e6, 1e-3)
        u, _ = network_velocity(ts.W, ts.b, transform_inputs(x, "raw"), ts, cfg)
        return learner.loss_terms(u, ts, cfg)[:, 0].numpy()

    h0, h1, h3 = loss_at(s.W, s.b), loss_at(outs[1].W, outs[1].b), loss_at(outs[3].W, outs[3].b)
    assert (h1 < h0).all() and (h3 < h1).all()
    assert np.array_equal(outs[3].loss, outs[1].loss)
    assert np.array_equal(outs[3].grad_norm, outs[1].grad_norm)
    _close(outs[1].loss[:, 0], h0)


def test_numba_equals_reference_at_coincident_positions_and_on_destination():
    s = as_numpy(random_input(n=4, seed=1))
    s.r[1] = s.r[0]
    s.v[1] = s.v[0]
    s.dest[2] = s.r[2]
    ref = step_arrays(s, ModelConfig(kernel="torch"))
    fast = step_arrays(s, ModelConfig(kernel="numba"))
    assert all(np.isfinite(getattr(fast, f)).all() for f in FIELDS)
    assert_close(ref, fast)


@pytest.mark.parametrize("mode", ["elman", "settle-2"])
def test_numba_float32_option(mode):
    """Every output in float32, within float32 round-off of the float64 reference."""
    s = as_numpy(random_input(n=5, k=2, seed=2, dtype=torch.float32))
    fast = step_arrays(s, ModelConfig(kernel="numba", dtype="float32", recurrence=mode))
    ref32 = step_arrays(s, ModelConfig(kernel="torch", dtype="float32", recurrence=mode))
    s64 = s.map_arrays(lambda a: a.astype(np.float64))
    ref64 = step_arrays(s64, ModelConfig(kernel="torch", recurrence=mode))
    for f in FIELDS:
        a = getattr(fast, f)
        assert a.dtype == np.float32, f
        scale = np.maximum(1.0, np.abs(getattr(ref64, f)))
        assert np.max(np.abs(a - getattr(ref64, f)) / scale) < 1e-4, f
        assert np.max(np.abs(a - getattr(ref32, f)) / scale) < 1e-4, f


def test_chunked_all_pairs_equals_unchunked(monkeypatch):
    s = random_input(n=40, k=7, seed=3)
    br, bv = torch.cat((s.r, s.sensed_r)), torch.cat((s.v, s.sensed_v))
    whole = invariants.all_pairs(s.r, s.v, br, bv, 1e-3)
    monkeypatch.setattr(invariants, "CHUNK_PAIRS", 50)  # one row of 47 bodies per block
    chunked = invariants.all_pairs(s.r, s.v, br, bv, 1e-3)
    assert torch.equal(whole[0], chunked[0]) and torch.equal(whole[1], chunked[1])


def test_runs_with_either_kernel_agree_over_many_steps():
    base = RunConfig(world=WorldConfig(n=12, size=2500), seed=4)
    sims = [
        kinematic_world(dataclasses.replace(base, model=ModelConfig(kernel=k)))
        for k in ("numba", "torch")
    ]
    for _ in range(100):
        a, b = (sim.step() for sim in sims)
    assert np.allclose(a.r_next, b.r_next, rtol=1e-8, atol=1e-8)
    assert np.allclose(a.loss, b.loss, rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("mode", ["elman", "settle-2"])
def test_threaded_blocks_give_the_serial_result_bit_for_bit(monkeypatch, mode):
    from bridge.model import kernels

    s = as_numpy(random_input(n=150, k=6, seed=8, spread=3000))  # 3 blocks, the last partial
    cfg = ModelConfig(recurrence=mode, order=1)
    serial = step_arrays(s, cfg)
    monkeypatch.setattr(kernels, "PARALLEL_PAIRS", 0)
    threaded = step_arrays(s, cfg)
    for f in FIELDS:
        assert np.array_equal(getattr(serial, f), getattr(threaded, f)), f
    assert_close(step_arrays(s, dataclasses.replace(cfg, kernel="torch")), threaded)


def test_the_threaded_step_says_it_compiles_when_sensed_cars_first_tip_a_step_into_it(
    monkeypatch, caplog
):
    """runner.will_compile forecasts from the learners alone; SUMO's cars can tip a later
    step into the threaded one (learners x bodies >= PARALLEL_PAIRS), whose first compile
    takes ~30 s: kernels.step_outputs says so then, once a process."""
    import logging
    import threading

    from bridge.core import jit as aot
    from bridge.model import kernels

    class Uncompiled:  # as numba's dispatcher before its first call, with no disk cache
        def __init__(self):
            self.signatures, self.calls = [], 0

        def __call__(self, *args):
            self.calls += 1
            self.signatures = ["(compiled)"]

    fake = Uncompiled()
    cfg = ModelConfig()
    alone, among = as_numpy(random_input(n=6)), as_numpy(random_input(n=6, k=6))
    step_arrays(alone, cfg)  # (warm: without the build, the serial step compiles here)
    monkeypatch.setattr(kernels, "step_parallel", fake)
    monkeypatch.setattr(kernels, "PARALLEL_PAIRS", 6 * 12)  # 36 pairs alone, 72 among cars
    monkeypatch.setattr(aot, "compiles", lambda d: not d.signatures)
    monkeypatch.setattr(aot, "_announced", threading.Event())
    with caplog.at_level(logging.INFO, logger="bridge"):
        step_arrays(alone, cfg)
        assert caplog.messages == [] and fake.calls == 0  # serial: nothing to say
        step_arrays(among, cfg)
        step_arrays(among, cfg)
        assert fake.calls == 2 and caplog.messages == [aot.COMPILING]
        aot.announce()  # (the runner's forecast, had it been due: said already)
    assert caplog.messages == [aot.COMPILING]


@pytest.mark.parametrize("kernel", ["numba", "torch"])
@pytest.mark.parametrize("mode", ["elman", "settle-2"])
def test_a_gradient_clip_that_does_not_bind_changes_nothing(kernel, mode):
    s = as_numpy(random_input(n=6, k=2, seed=21, spread=500))
    free = step_arrays(s, ModelConfig(recurrence=mode, kernel=kernel))
    norms = free.grad_norm
    assert norms.max() > 3 * norms.min()  # a clip between them binds for some only
    loose = step_arrays(
        s, ModelConfig(recurrence=mode, kernel=kernel, grad_clip=2 * float(norms.max()))
    )
    for f in FIELDS:
        assert np.array_equal(getattr(loose, f), getattr(free, f)), f
    c = float(np.median(norms))
    mixed = step_arrays(s, ModelConfig(recurrence=mode, kernel=kernel, grad_clip=c))
    under = norms <= c
    assert under.any() and (~under).any()
    np.testing.assert_array_equal(mixed.W[under], free.W[under])
    np.testing.assert_array_equal(mixed.b[under], free.b[under])
    # where it binds, the step is eta * c long (eta = 0.5)
    step_len = np.sqrt(((mixed.W - s.W) ** 2).sum((1, 2)) + ((mixed.b - s.b) ** 2).sum(1))
    np.testing.assert_allclose(step_len[~under], 0.5 * c, rtol=1e-9)
    np.testing.assert_array_equal(mixed.grad_norm, norms)


def _output_rows_zero(s, w_out):
    """The output pre-activations w are ``w_out`` exactly (zero output weights, biases w)."""
    s.W[:, 24:, :] = 0.0
    s.b[:, 24:] = w_out
    return s


@pytest.mark.parametrize("mode", ["elman", "sync", "settle-3"])
def test_kernel_near_and_at_z_zero_equals_autograd(mode):
    """|z|^2 below Z_TINY (the forward direction, zero gradient) and just above it (the
    general branch with its 1/|z| gradient), against the autograd reference."""
    s = as_numpy(random_input(n=4, k=1, seed=22, spread=800))
    # w = 0 (z = 0); w = 5e-16 (|z|^2 ~ 1e-32 < Z_TINY); w = 5e-14 (|z|^2 ~ 2e-28)
    w = np.array([[0.0, 0.0], [5e-16, -5e-16], [5e-14, 5e-14], [-5e-14, 2e-14]])
    s = _output_rows_zero(s, w)
    cfg = ModelConfig(recurrence=mode)
    ref = step_arrays(s, dataclasses.replace(cfg, kernel="torch"))
    fast = step_arrays(s, dataclasses.replace(cfg, kernel="numba"))
    assert_close(ref, fast)
    # pass 1 moved the first two forward along the heading at sigma(0) = 1/2 ... and
    # their gradient is exactly zero, so pass 2 is pass 1
    for out in (ref, fast):
        assert np.array_equal(out.W[:2], s.W[:2]) and np.array_equal(out.b[:2], s.b[:2])
        np.testing.assert_allclose(out.v_next[:2], 0.5 * s.heading[:2], rtol=1e-15)
        assert out.grad_norm[2] > 1e10  # 1/|z| really was large: the other branch


def _pass1_velocity(s, cfg):
    """u = v(t + eps) of pass 1, from the reference's functions: ``[n, 2]``."""
    ts = s.map_arrays(torch.as_tensor)
    br, bv = bodies(ts)
    x = invariants.activation_invariants(
        ts.r, ts.v, ts.dest, br, bv, cfg.lambda1, cfg.lambda2, cfg.distance_floor, cfg.cutoff
    )
    return network_velocity(ts.W, ts.b, transform_inputs(x, cfg.inputs), ts, cfg)[0].numpy()


@pytest.mark.parametrize("mode", ["elman", "settle-2"])
def test_kernel_below_the_distance_floor_equals_autograd(mode):
    """Pairs and a destination closer than distance_floor (1e-3) but not coincident, at t
    (the inputs) and at the estimated next state (the loss), against autograd."""
    s = as_numpy(random_input(n=5, seed=23, spread=600))
    cfg = ModelConfig(order=1, recurrence=mode)
    s.r[1] = s.r[0] + (3e-4, -4e-4)  # inputs: a pair 5e-4 apart
    s.dest[2] = s.r[2] + (-2e-4, 1e-4)  # phi3: 2.2e-4 from R
    # particle 3 ignores its inputs, so its pass 1 (and rho3) does not move with r4
    s.W[3, :, :4] = 0.0
    rho3 = s.r[3] + 0.5 * (s.v[3] + _pass1_velocity(s, cfg)[3])
    s.dest[3] = rho3 + (4e-4, 2e-4)  # phi0 at 4.5e-4 from R
    s.r[4] = rho3 - s.v[4] + (-1e-4, 3e-4)  # its estimate r4 + eps v4: 3.2e-4 from rho3
    rho = s.r + 0.5 * (s.v + _pass1_velocity(s, cfg))
    np.testing.assert_allclose(rho[3], rho3, rtol=0, atol=1e-12)
    assert np.hypot(*(rho[3] - s.dest[3])) < 1e-3
    assert np.hypot(*(rho[3] - (s.r[4] + s.v[4]))) < 1e-3
    ref = step_arrays(s, dataclasses.replace(cfg, kernel="torch"))
    fast = step_arrays(s, dataclasses.replace(cfg, kernel="numba"))
    assert all(np.isfinite(getattr(fast, f)).all() for f in FIELDS)
    assert fast.loss[3, 2] > 1e14  # lambda1 / floor^3: the floor really was hit
    assert_close(ref, fast)


# -- each compiled equation against the reference function it mirrors -------------------

from bridge.model import equations as E  # noqa: E402
from bridge.model import kernels as K  # noqa: E402
from bridge.model import kinematics, learner, network  # noqa: E402

RNG_SEED = 31


def _t(a, grad=False):
    return torch.tensor(np.asarray(a, np.float64), requires_grad=grad)


def _grad(y, *xs):
    return [g.numpy() for g in torch.autograd.grad(y.sum(), xs, retain_graph=True)]


def _close(a, b, rtol=1e-12):
    """|a - b| <= rtol max(1, |b|), element by element."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    assert a.shape == b.shape
    err = np.abs(a - b) / np.maximum(1.0, np.abs(b))
    assert err.max(initial=0.0) <= rtol, (err.max(), np.unravel_index(err.argmax(), err.shape))


def _assert_pair_matches_autograd(dr, dv, extent):
    """E.pair (floor 1e-3) on each row of dr, dv ``[p, 2]`` against
    invariants.pair_kernel and its autograd gradients."""
    got = np.array([E.pair(*a, *b, 1e-6, extent, 1e-3) for a, b in zip(dr, dv, strict=True)])
    tdr, tdv = _t(dr, True), _t(dv, True)
    p1, p2 = invariants.pair_kernel(tdr, tdv, 1e-3, extent)
    _close(got[:, 0], p1.detach())
    _close(got[:, 1], p2.detach())
    _close(got[:, 2:4], _grad(p1, tdr)[0])
    g2r, g2v = _grad(p2, tdr, tdv)
    _close(got[:, 4:6], g2r)
    _close(got[:, 6:8], g2v)


def test_equation_pair_kernel_and_its_gradient():
    rng = np.random.default_rng(RNG_SEED)
    dr = rng.normal(0, 50, (40, 2))
    dr[:5] *= 1e-5  # below the distance floor 1e-3
    dv = rng.normal(0, 0.5, (40, 2))
    _assert_pair_matches_autograd(dr, dv, 0.0)


@pytest.mark.parametrize("extent", [140.0, 260.0])
def test_equation_size_aware_pair_kernel_and_its_gradient(extent):
    """pair() with an extent against invariants.pair_kernel: open gaps, gaps closed below
    the floor (centres inside the extent) and centres below the floor themselves."""
    rng = np.random.default_rng(RNG_SEED + 7)
    radius = np.concatenate(
        (
            rng.uniform(extent + 1.0, 900.0, 30),
            rng.uniform(1.0, extent, 6),
            [extent + 5e-4, extent - 5e-4, 1e-5, 0.0],
        )
    )
    angle = rng.uniform(0, 2 * np.pi, len(radius))
    dr = radius[:, None] * np.stack((np.cos(angle), np.sin(angle)), 1)
    dv = rng.normal(0, 0.5, dr.shape)
    _assert_pair_matches_autograd(dr, dv, extent)


def test_equation_destination_inputs():
    rng = np.random.default_rng(RNG_SEED + 1)
    to, v = rng.normal(0, 300, (30, 2)), rng.normal(0, 0.5, (30, 2))
    to[:3] *= 1e-7  # on the destination, within the floor
    got = np.array([E.destination_inputs(*a, *b, 1e-6) for a, b in zip(to, v, strict=True)])
    phi3, phi4 = invariants.destination_terms(_t(to), _t(v), _t(np.zeros_like(to)), 1e-3)
    _close(got[:, 0], phi3)
    _close(got[:, 1], phi4)


def test_equation_log_input():
    x = np.array([[0.0, -0.0, 1.0, 2.0], [1e-300, -3.5, 5.0, 6.0], [1e4, -1e15, 0.0, 0.0]])
    ref = network.transform_inputs(_t(x), "log1p")[:, :2].numpy()
    _close([[E.log_input(a) for a in row[:2]] for row in x], ref, rtol=1e-15)


@pytest.mark.parametrize("speed_floor", [0.5, 0.3, 0.0])
def test_equation_velocity_activation_and_its_backward(speed_floor):
    model = K.model_of(ModelConfig(speed_floor=speed_floor), False, np.inf)
    sf, sk = model.speed_floor, model.speed_k
    rng = np.random.default_rng(RNG_SEED + 2)
    w = rng.normal(0, 6, (40, 2))
    w[:3] = [[0.0, 0.0], [5e-16, -5e-16], [5e-14, 5e-14]]  # |z|^2: 0, < Z_TINY, just above
    a = rng.uniform(0, 2 * np.pi, 40)
    hd = np.stack((np.cos(a), np.sin(a)), 1)
    g_u = rng.normal(0, 1, (40, 2))
    got = [E.velocity(*w[i], *hd[i], 1.3, sf, sk) for i in range(40)]
    tw = _t(w, True)
    u = network.velocity_activation(tw, _t(hd), 1.3, speed_floor)
    _close([g[:2] for g in got], u.detach())
    (ref_gw,) = _grad((u * _t(g_u)).sum(-1), tw)
    back = [E.velocity_backward(*g_u[i], *hd[i], *got[i][2:], 1.3, sf, sk) for i in range(40)]
    _close(back, ref_gw, rtol=1e-10)
    assert back[0] == back[1] == (0.0, 0.0)


def test_equation_kinematics():
    rng = np.random.default_rng(RNG_SEED + 3)
    r, v, vn = rng.normal(0, 100, (20, 2)), rng.normal(0, 1, (20, 2)), rng.normal(0, 1, (20, 2))
    vn[:2] = 0.0  # at rest: the previous heading is kept
    prev = rng.normal(0, 1, (20, 2))
    prev /= np.hypot(*prev.T)[:, None]
    moved = [[E.trapezoid(r[i, k], v[i, k], vn[i, k], 0.7) for k in range(2)] for i in range(20)]
    _close(moved, kinematics.integrate(_t(r), _t(v), _t(vn), 0.7), rtol=1e-15)
    head = [E.heading(*vn[i], *prev[i]) for i in range(20)]
    _close(head, kinematics.heading_of(_t(vn), _t(prev)), rtol=1e-15)


def test_equation_phi0_and_its_gradient():
    """phi0 of :func:`bridge.model.learner.loss_terms` (one particle alone: phi1 = phi2 = 0);
    its gradient in rho is its gradient in r (rho = r + eps/2 (v + u))."""
    rng = np.random.default_rng(RNG_SEED + 4)
    cfg = ModelConfig(eps=0.8, v_max=1.5)
    for case in range(12):
        r, v = rng.normal(0, 200, (1, 2)), rng.normal(0, 0.5, (1, 2))
        u = rng.normal(0, 0.5, (1, 2))
        dest = r + 0.4 * (v + u) + (rng.normal(0, 300, 2) if case > 2 else 1e-4 * case)
        tr, tu = _t(r, True), _t(u, True)
        s = StepInput(
            W=_t(np.zeros((1, 26, 28))),
            b=_t(np.zeros((1, 26))),
            h=_t(np.zeros((1, 24))),
            r=tr,
            v=_t(v),
            heading=_t([[1.0, 0.0]]),
            dest=_t(dest),
            sensed_r=_t(np.zeros((0, 2))),
            sensed_v=_t(np.zeros((0, 2))),
        )
        phi0 = learner.loss_terms(tu, s, cfg)[:, 1]
        g_r, g_u = _grad(phi0, tr, tu)
        rho = r + 0.5 * cfg.eps * (v + u)
        got = E.phi0_terms(*u[0], *(rho - dest)[0], cfg.v_max, cfg.distance_floor**2)
        _close(got[0], phi0.detach()[0])
        _close(got[3:], g_r[0], rtol=1e-10)
        _close(np.array(got[1:3]) + 0.5 * cfg.eps * np.array(got[3:]), g_u[0], rtol=1e-10)


def _kernel_args(s, cfg, nl=None):
    """The kernel's structures for a numpy StepInput."""
    br = np.concatenate((s.r, s.sensed_r))
    bv = np.concatenate((s.v, s.sensed_v))
    if nl is None:
        nbr, model = K.NeighbourCSR(K._NO_OFFSETS, K._NO_NEIGHBOURS), K.model_of(cfg, False, np.inf)
    else:
        nbr = K.NeighbourCSR(*nl.lists(br, bv, len(s.r)))
        model = K.model_of(cfg, True, cfg.cutoff**2)
    return (
        K.Net(s.W, s.b, s.h),
        K.Learners(s.r, s.v, s.heading, s.dest),
        K._bodies(br, bv, model.shift),
        nbr,
        model,
    )


def _scratch(n, k):
    e = np.empty
    return K.Scratch(
        e((n, k + 1, 26)),
        e((n, k + 1, 28)),
        e((n, 4)),
        e((n, 8)),
        e((n, 2)),
        e((n, 2)),
        e((n, 2)),
        e((n, 4)),
        e((n, 2)),
    )


@pytest.mark.parametrize("order", [0, 1])
def test_equation_bodies_estimates(order):
    s = as_numpy(random_input(n=5, k=3, seed=40))
    cfg = ModelConfig(order=order, eps=0.6)
    bod = _kernel_args(s, cfg)[2]
    rho, u = kinematics.estimate_others(
        _t(np.concatenate((s.r, s.sensed_r))), _t(np.concatenate((s.v, s.sensed_v))), 0.6, order
    )
    _close(np.stack((bod.ex, bod.ey), 1), rho, rtol=1e-15)
    _close(np.stack((bod.vx, bod.vy), 1), u, rtol=0)


@pytest.mark.parametrize(("cutoff", "extent"), [(None, 0.0), (250.0, 0.0), (None, 120.0)])
def test_equation_input_and_loss_sums(cutoff, extent):
    from bridge.model.neighbours import NeighbourList

    s = as_numpy(random_input(n=12, k=4, seed=41, spread=700))
    cfg = ModelConfig(cutoff=cutoff, order=1, extent=extent)
    nl = None if cutoff is None else NeighbourList(cutoff, cfg.skin, cfg.eps, cfg.v_max)
    net, lrn, bod, nbr, model = _kernel_args(s, cfg, nl)
    n = len(s.r)
    got = np.empty((n, 8))
    E.input_sums(0, n, lrn, bod, nbr, model, got)
    br, bv = np.concatenate((s.r, s.sensed_r)), np.concatenate((s.v, s.sensed_v))
    ref = invariants.all_pairs(_t(s.r), _t(s.v), _t(br), _t(bv), 1e-3, cutoff, extent)
    _close(got[:, 0], ref[0])
    _close(got[:, 1], ref[1])
    # the loss's sums at some (rho, u) over the others' first-order estimates
    rng = np.random.default_rng(42)
    rho, u = s.r + rng.normal(0, 1, (n, 2)), rng.normal(0, 0.5, (n, 2))
    E.loss_sums(0, n, rho, u, bod, nbr, model, got)
    trho, tu = _t(rho, True), _t(u, True)
    p1, p2 = invariants.all_pairs(trho, tu, _t(br + bv), _t(bv), 1e-3, cutoff, extent)
    _close(got[:, 0], p1.detach())
    _close(got[:, 1], p2.detach())
    _close(got[:, 2:4], _grad(p1, trho)[0])
    g2rho, g2u = _grad(p2, trho, tu)
    _close(got[:, 4:6], g2rho)
    _close(got[:, 6:8], g2u)


MODES = ["elman", "sync", "settle-1", "settle-2", "settle-4"]


@pytest.mark.parametrize("mode", MODES)
def test_equation_forward(mode):
    s = as_numpy(random_input(n=7, seed=43))
    cfg = ModelConfig(recurrence=mode)
    net, _, _, _, model = _kernel_args(s, cfg)
    scr = _scratch(7, model.K)
    x = np.random.default_rng(44).normal(0, 1, (7, 4))
    scr.xn[:] = x
    hrow = K._forward(net, 0, 7, model, scr)
    w, h = network.forward(_t(s.W), _t(s.b), _t(x), _t(s.h), mode, cfg.settle_steps)
    _close(scr.w, w)
    if not mode.startswith("settle"):  # settle-K carries nothing
        _close(np.maximum(scr.ys[:, hrow, :24], 0.0), h)


def _fma(a: float, b: float, c: float) -> float:
    """a b + c rounded once (Fraction is exact; float() of it rounds to nearest even)."""
    from fractions import Fraction

    return float(Fraction(a) * Fraction(b) + Fraction(c))


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_receivers_sum_in_four_chains_of_fused_multiply_adds_bit_for_bit(dtype):
    """The network passes' dot products keep the summation order the outputs were measured
    with (bench.md, round 9): a_l = fma(W[j], x[j], a_l) over j = l, l + 4, ... from 0,
    then b + ((a0 + a1) + (a2 + a3)), computed here exactly, rounded once per FMA. The
    magnitudes spread over 10^+-1, so that unfused sums give other bits (checked)."""
    rng = np.random.default_rng(7)

    def spread(*shape):
        return rng.normal(0, 1, shape) * 10.0 ** rng.uniform(-1, 1, shape)

    n, rows, klo = 3, 2, 3
    W = spread(n, 26, 28).astype(dtype)  # float32 W (--dtype float32), float64 scratch
    b, ss = spread(n, 26).astype(dtype), spread(n, rows, 28)
    ys = np.zeros((n, rows, 26))
    K._receivers(
        K.Net(W, b, np.zeros((n, 24), dtype)),
        np.int64(0),
        np.int64(n),
        ss,
        np.int64(1),
        np.int64(klo),
        np.int64(26),
        ys,
        np.int64(0),
    )
    unfused = 0
    for i in range(n):
        for k in range(klo, 26):
            w, x = W[i, k].astype(np.float64).tolist(), ss[i, 1].tolist()
            a, p = [0.0] * 4, [0.0] * 4
            for j in range(28):
                a[j % 4] = _fma(w[j], x[j], a[j % 4])
                p[j % 4] = p[j % 4] + w[j] * x[j]
            want = float(b[i, k]) + ((a[0] + a[1]) + (a[2] + a[3]))
            assert ys[i, 0, k] == want, (i, k)
            unfused += want != float(b[i, k]) + ((p[0] + p[1]) + (p[2] + p[3]))
    assert unfused > 10  # the data tells a fused sum from an unfused one
    assert (ys[:, 0, :klo] == 0).all() and (ys[:, 1] == 0).all()  # only the rows asked for


@pytest.mark.parametrize("clip", [None, 0.05])
@pytest.mark.parametrize("mode", MODES)
def test_equation_update_back_through_the_receivers(mode, clip):
    """Given dH/dw, the compiled update equals autograd through network.forward, then
    learner.clip_gradients and Q - eta dH/dQ."""
    s = as_numpy(random_input(n=7, seed=45))
    cfg = ModelConfig(recurrence=mode, grad_clip=clip, eta=0.3)
    net, _, _, _, model = _kernel_args(s, cfg)
    scr = _scratch(7, model.K)
    rng = np.random.default_rng(46)
    x, gw = rng.normal(0, 1, (7, 4)), rng.normal(0, 1, (7, 2))
    scr.xn[:] = x
    K._forward(net, 0, 7, model, scr)
    scr.gw[:] = gw
    out = K.Outputs(np.empty_like(s.W), np.empty_like(s.b), *(None,) * 6, np.empty(7))
    update = K._settle_update if mode.startswith("settle") else K._rank_one_update
    update(net, 0, 7, model, scr, out)
    tW, tb = _t(s.W, True), _t(s.b, True)
    w, _ = network.forward(tW, tb, _t(x), _t(s.h), mode, cfg.settle_steps)
    gW, gb = torch.autograd.grad((w * _t(gw)).sum(), (tW, tb))
    cW, cb, norm = learner.clip_gradients(gW, gb, clip)
    _close(out.grad_norm, norm, rtol=1e-10)
    _close(out.W, s.W - 0.3 * cW.numpy(), rtol=1e-12)
    _close(out.b, s.b - 0.3 * cb.numpy(), rtol=1e-12)
    if clip is not None:
        assert (norm.numpy() > clip).all()  # the clip really binds


def test_structures_match_the_step_output_and_a_swap_fails_typing():
    from numba.core.errors import TypingError

    assert K.Outputs._fields == tuple(f.name for f in dataclasses.fields(learner.StepOutput))
    s = as_numpy(random_input(n=3, seed=47))
    cfg = ModelConfig()
    n = len(s.r)
    out = K.Outputs(
        np.empty_like(s.W),
        np.empty_like(s.b),
        np.empty_like(s.h),
        *(np.empty((n, 2)) for _ in range(3)),
        np.empty((n, 4)),
        np.empty((n, 4)),
        np.empty(n),
    )
    net, lrn = K.Net(s.W, s.b, s.h), K.Learners(s.r, s.v, s.heading, s.dest)
    nbr, model = K.NeighbourCSR(K._NO_OFFSETS, K._NO_NEIGHBOURS), K.model_of(cfg, False, np.inf)
    K.step_serial(tuple(net), tuple(lrn), s.r, s.v, tuple(nbr), tuple(model), tuple(out))
    ref = step_arrays(s, cfg)
    for f in FIELDS:
        assert np.array_equal(getattr(out, f), getattr(ref, f)), f
    with pytest.raises((TypingError, TypeError), match="positional arguments"):
        K.step_serial(tuple(lrn), tuple(net), s.r, s.v, tuple(nbr), tuple(model), tuple(out))


def test_the_compiled_path_never_loads_torch():
    """torch costs 1.4 s to import; the CLI and the numba kernel must run without it."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "import bridge.cli\n"
        "from bridge import RunConfig, WorldConfig, kinematic_world\n"
        "kinematic_world(RunConfig(world=WorldConfig(n=5, size=2000), seed=0)).run(3)\n"
        "print('torch' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_helpers_are_compiled_once_whatever_the_mode_and_the_block():
    """numba compiles a helper again for every distinct literal argument (the first run
    compiled _receivers four times, _particles once more for lo = 0): the helpers get
    no literal arguments. Only _learn's ``first`` is literal, and its second version
    compiles only for runs with more than one gradient step."""
    from numba.core import types

    s = as_numpy(random_input(n=70, k=3, seed=9, spread=2000))  # two blocks
    for mode in ("elman", "sync", "settle-2"):
        step_arrays(s, ModelConfig(recurrence=mode))

    def compiled(helper):
        # what this process compiled, and what any process compiled from this source
        # (numba's cache index; a helper loaded inside its caller's cache is not listed
        # in its own dispatcher)
        index = helper._cache._cache_file._load_index()
        return set(helper.signatures) | {key[0] for key in index}

    for helper in (
        K._receivers,
        K._senders,
        K._particles,
        K._forward,
        E.input_sums,
        E.loss_sums,
        K._rank_one_update,
        K._settle_update,
    ):
        literal = [t for sig in compiled(helper) for t in sig if isinstance(t, types.Literal)]
        assert not literal, (helper.py_func.__name__, literal)
    firsts = {sig[-1] for sig in compiled(K._learn)}
    assert types.literal(True) in firsts
    assert firsts <= {types.literal(True), types.literal(False)}


@pytest.mark.parametrize("threaded", [False, True])
@pytest.mark.parametrize("mode, steps", [("elman", 1), ("settle-2", 1), ("elman", 2)])
def test_grad_norm_certifies_the_new_parameters(monkeypatch, threaded, mode, steps):
    """grad_norm is NaN where the new W or b is not finite and the norm elsewhere, in the
    serial and the threaded step: the coupling proves W finite from it without reading W
    again."""
    from bridge.model import kernels

    if threaded:
        monkeypatch.setattr(kernels, "PARALLEL_PAIRS", 0)
    s = as_numpy(random_input(n=5, k=2, seed=12, spread=800))
    cfg = ModelConfig(recurrence=mode, grad_steps=steps)
    clean = step_arrays(s, cfg)
    ref = step_arrays(s, dataclasses.replace(cfg, kernel="torch"))
    np.testing.assert_allclose(clean.grad_norm, ref.grad_norm, rtol=1e-10)
    for field, where in (("W", (2, 25, 27)), ("b", (3, 25))):  # last updated entries
        bad = dataclasses.replace(s, **{field: getattr(s, field).copy()})
        getattr(bad, field)[where] = np.inf
        out = step_arrays(bad, cfg)
        k = where[0]
        assert not np.isfinite(getattr(out, field)[k]).all()
        assert np.isnan(out.grad_norm[k])
        others = np.arange(5) != k
        np.testing.assert_array_equal(out.grad_norm[others], clean.grad_norm[others])
