"""The neighbour list against all-pairs."""

import dataclasses

import numpy as np
import pytest
from conftest import random_input
from test_kernels import as_numpy, assert_close

from bridge import RunConfig, WorldConfig, kinematic_world
from bridge.core.config import ModelConfig
from bridge.model.learner import step_arrays
from bridge.model.neighbours import NeighbourList, build_csr, pair_bounds, phi1_tail_bound


@pytest.mark.parametrize("side", [12000.0, 1500.0])  # rows of ~4 (insertion sort), ~270
def test_csr_lists_match_brute_force(side):
    rng = np.random.default_rng(0)
    pos = rng.uniform(-3000, side - 3000, (400, 2))
    pos[7] = pos[3]  # coincident points are neighbours
    offsets, nbrs = build_csr(pos, 300, 700.0)
    d = np.hypot(*(pos[:300, None] - pos[None]).transpose(2, 0, 1))
    for i in range(300):
        expect = np.flatnonzero((d[i] < 700.0) & (np.arange(400) != i))
        assert np.array_equal(nbrs[offsets[i] : offsets[i + 1]], expect)


def test_cutoff_kernel_equals_cutoff_reference():
    s = as_numpy(random_input(n=60, k=10, seed=5, spread=4000))
    cfg = ModelConfig(cutoff=900.0)
    nl = NeighbourList(900.0, 100.0, 1.0, 1.0)
    fast = step_arrays(s, cfg, nl)
    ref = step_arrays(s, dataclasses.replace(cfg, kernel="torch"))
    assert_close(ref, fast)


@pytest.mark.parametrize("cutoff", [600.0, 1200.0, 2400.0])
def test_cutoff_error_within_stated_bound(cutoff):
    s = as_numpy(random_input(n=80, seed=6, spread=6000))
    exact = step_arrays(s, ModelConfig())
    cut = step_arrays(s, ModelConfig(cutoff=cutoff), NeighbourList(cutoff, 100.0, 1.0, 1.0))
    br = np.concatenate((s.r, s.sensed_r))
    d = np.hypot(*(s.r[:, None] - br[None]).transpose(2, 0, 1))
    omitted = (d >= cutoff - 2.0).sum(1)  # the estimates move pairs by < 2 units
    dv_max = 2 * np.abs(np.hypot(*s.v.T)).max() + 1.0
    bound = pair_bounds(cutoff, 1e6, 1e6, dv_max)
    assert np.all(np.abs(cut.inputs[:, 0] - exact.inputs[:, 0]) <= omitted * bound["phi1"])
    assert np.all(np.abs(cut.inputs[:, 1] - exact.inputs[:, 1]) <= omitted * bound["phi2"])
    assert np.all(np.abs(cut.loss[:, 2] - exact.loss[:, 2]) <= omitted * bound["phi1"] * 1.01)
    # the uniform-density tail bound of phi1 holds on average for uniform bodies
    density = len(br) / 6000**2
    assert np.mean(exact.inputs[:, 0] - cut.inputs[:, 0]) <= phi1_tail_bound(cutoff, 1e6, density)


def test_list_is_rebuilt_only_when_needed_and_stays_exact():
    cfg = RunConfig(model=ModelConfig(cutoff=800.0, skin=60.0), world=WorldConfig(n=40), seed=1)
    exact_cfg = dataclasses.replace(cfg, model=ModelConfig(cutoff=800.0, kernel="torch"))
    a, b = kinematic_world(cfg), kinematic_world(exact_cfg)
    for _ in range(60):
        ra, rb = a.step(), b.step()
    assert np.allclose(ra.r_next, rb.r_next, rtol=1e-9, atol=1e-9)
    # speeds <= 0.804 and a skin of 60: a rebuild at most every ~20 steps
    assert 2 <= a.neighbours.rebuilds <= 8
