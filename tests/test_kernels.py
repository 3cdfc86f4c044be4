"""The compiled kernel against the torch/autograd reference (the oracle)."""

import dataclasses

import numpy as np
import pytest
import torch
from conftest import random_input

from bridge import RunConfig, WorldConfig, invariants, kinematic_world
from bridge.config import ModelConfig
from bridge.learner import StepInput, step_arrays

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


def test_numba_float32_option():
    s = as_numpy(random_input(n=5, seed=2, dtype=torch.float32))
    fast = step_arrays(s, ModelConfig(kernel="numba", dtype="float32"))
    ref = step_arrays(s, ModelConfig(kernel="torch", dtype="float32"))
    assert fast.W.dtype == np.float32
    assert np.allclose(fast.v_next, ref.v_next, atol=1e-5)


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
