"""The compiled kernel against the torch/autograd reference (the oracle)."""

import dataclasses

import numpy as np
import pytest
import torch
from conftest import random_input

from bridge import RunConfig, WorldConfig, invariants, kinematic_world
from bridge.config import ModelConfig
from bridge.learner import StepInput, bodies, network_velocity, step_arrays
from bridge.network import transform_inputs

FIELDS = ("W", "b", "h", "v_next", "r_next", "heading_next", "inputs", "loss", "grad_norm")


def as_numpy(s):
    return StepInput(**{f.name: getattr(s, f.name).numpy() for f in dataclasses.fields(s)})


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
    s64 = StepInput(**{f.name: getattr(s, f.name).astype(np.float64)
                       for f in dataclasses.fields(s)})  # fmt: skip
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
    sims = [kinematic_world(dataclasses.replace(base, model=ModelConfig(kernel=k)))
            for k in ("numba", "torch")]  # fmt: skip
    for _ in range(100):
        a, b = (sim.step() for sim in sims)
    assert np.allclose(a.r_next, b.r_next, rtol=1e-8, atol=1e-8)
    assert np.allclose(a.loss, b.loss, rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("mode", ["elman", "settle-2"])
def test_threaded_blocks_give_the_serial_result_bit_for_bit(monkeypatch, mode):
    from bridge import kernels

    s = as_numpy(random_input(n=150, k=6, seed=8, spread=3000))  # 3 blocks, the last partial
    cfg = ModelConfig(recurrence=mode, order=1)
    serial = step_arrays(s, cfg)
    monkeypatch.setattr(kernels, "PARALLEL_PAIRS", 0)
    threaded = step_arrays(s, cfg)
    for f in FIELDS:
        assert np.array_equal(getattr(serial, f), getattr(threaded, f)), f
    assert_close(step_arrays(s, dataclasses.replace(cfg, kernel="torch")), threaded)


@pytest.mark.parametrize("kernel", ["numba", "torch"])
@pytest.mark.parametrize("mode", ["elman", "settle-2"])
def test_a_gradient_clip_that_does_not_bind_changes_nothing(kernel, mode):
    s = as_numpy(random_input(n=6, k=2, seed=21, spread=500))
    free = step_arrays(s, ModelConfig(recurrence=mode, kernel=kernel))
    norms = free.grad_norm
    assert norms.max() > 3 * norms.min()  # a clip between them binds for some only
    loose = step_arrays(s, ModelConfig(recurrence=mode, kernel=kernel,
                                       grad_clip=2 * float(norms.max())))  # fmt: skip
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
    ts = StepInput(**{f.name: torch.as_tensor(getattr(s, f.name)) for f in dataclasses.fields(s)})
    br, bv = bodies(ts)
    x = invariants.activation_invariants(ts.r, ts.v, ts.dest, br, bv, cfg.lambda1, cfg.lambda2,
                                         cfg.distance_floor, cfg.cutoff)  # fmt: skip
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
