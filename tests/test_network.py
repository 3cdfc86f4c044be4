import dataclasses

import numpy as np
import pytest
import torch
from conftest import random_input

from bridge.core.config import ModelConfig
from bridge.model.invariants import activation_invariants
from bridge.model.learner import bodies, gradients, step_arrays
from bridge.model.network import (
    N_PARAMETERS,
    forward,
    init_parameters,
    trainable_mask,
    trainable_parameters,
    transform_inputs,
    velocity_activation,
)


def test_exactly_754_trainable_parameters_per_particle():
    W, b = init_parameters(np.random.default_rng(0), 3)
    assert W.shape == (3, 26, 28) and b.shape == (3, 26)
    assert W[0].size + b[0].size == 754 == N_PARAMETERS


def test_init_is_normal_with_std_0_1_and_nonzero_biases():
    W, b = init_parameters(np.random.default_rng(1), 200)
    assert abs(W.std() - 0.1) < 0.002 and abs(W.mean()) < 0.002
    assert np.all(b != 0)


@pytest.mark.parametrize("scale", [1e-3, 1.0, 5.0, 50.0, 1e4])
def test_speed_always_between_half_and_sigma_sqrt2_of_vmax(scale):
    g = torch.Generator().manual_seed(0)
    w = torch.randn(5000, 2, generator=g, dtype=torch.float64) * scale
    ang = torch.rand(5000, generator=g, dtype=torch.float64) * 2 * np.pi
    heading = torch.stack((torch.cos(ang), torch.sin(ang)), 1)
    for v_max in (1.0, 2.5):
        speed = velocity_activation(w, heading, v_max).norm(dim=1) / v_max
        assert speed.min() >= 0.5 - 1e-15
        assert speed.max() <= 1 / (1 + np.exp(-np.sqrt(2))) + 1e-15


@pytest.mark.parametrize("speed_floor", [0.0, 0.2])
def test_a_speed_floor_maps_the_speed_range_onto_floor_to_sigma_sqrt2(speed_floor):
    """|z| = 0 drives at the floor, |z| = sqrt 2 at sigma(sqrt 2), linearly in sigma(|z|)."""
    sig_max = 1 / (1 + np.exp(-np.sqrt(2)))
    w = torch.tensor([[0.0, 0.0], [1e4, 1e4], [5 * np.arctanh(0.6), 0.0]], dtype=torch.float64)
    heading = torch.tensor([[1.0, 0.0]] * 3, dtype=torch.float64)
    speed = velocity_activation(w, heading, 2.0, speed_floor).norm(dim=1) / 2.0
    expected_mid = speed_floor + (1 / (1 + np.exp(-0.6)) - 0.5) / (sig_max - 0.5) * (
        sig_max - speed_floor
    )
    assert speed[0].item() == pytest.approx(speed_floor, abs=1e-15)
    assert speed[1].item() == pytest.approx(sig_max, rel=1e-12)
    assert speed[2].item() == pytest.approx(expected_mid, rel=1e-12)


def test_zero_output_drives_forward_at_half_speed_with_finite_gradient():
    w = torch.zeros(1, 2, dtype=torch.float64, requires_grad=True)
    heading = torch.tensor([[0.0, 1.0]], dtype=torch.float64)
    v = velocity_activation(w, heading, 1.0)
    assert torch.allclose(v, torch.tensor([[0.0, 0.5]], dtype=torch.float64))
    v.sum().backward()
    assert torch.isfinite(w.grad).all()


def test_velocity_is_rotated_into_the_heading_frame():
    w = torch.tensor([[3.0, 1.0]], dtype=torch.float64)
    east = velocity_activation(w, torch.tensor([[1.0, 0.0]], dtype=torch.float64), 1.0)
    north = velocity_activation(w, torch.tensor([[0.0, 1.0]], dtype=torch.float64), 1.0)
    assert torch.allclose(north, torch.stack((-east[:, 1], east[:, 0]), 1))


def _net(n=4, seed=0):
    W, b = init_parameters(np.random.default_rng(seed), n)
    x = torch.tensor(np.random.default_rng(seed + 1).normal(size=(n, 4)))
    h = torch.tensor(np.abs(np.random.default_rng(seed + 2).normal(size=(n, 24))))
    return torch.tensor(W), torch.tensor(b), x, h


def test_elman_hidden_state_feeds_the_same_steps_outputs():
    W, b, x, h = _net()
    w, hid = forward(W, b, x, h, "elman")
    s_in = torch.cat((x, h), 1)
    expect_h = torch.relu(torch.einsum("nij,nj->ni", W[:, :24], s_in) + b[:, :24])
    s_out = torch.cat((x, expect_h), 1)
    expect_w = torch.einsum("nij,nj->ni", W[:, 24:], s_out) + b[:, 24:]
    assert torch.allclose(hid, expect_h) and torch.allclose(w, expect_w)


def test_sync_outputs_read_from_previous_hidden_state():
    W, b, x, h = _net()
    w, hid = forward(W, b, x, h, "sync")
    y = torch.einsum("nij,nj->ni", W, torch.cat((x, h), 1)) + b
    assert torch.allclose(w, y[:, 24:]) and torch.allclose(hid, torch.relu(y[:, :24]))


def test_settle_is_stateless_and_settle1_ignores_hidden_weights():
    W, b, x, h = _net()
    w1, hid1 = forward(W, b, x, h, "settle-2", settle_steps=2)
    w2, _ = forward(W, b, x, torch.zeros_like(h), "settle-2", settle_steps=2)
    assert torch.equal(w1, w2) and torch.count_nonzero(hid1) == 0
    w_s1, _ = forward(W, b, x, h, "settle-1", settle_steps=1)
    assert torch.allclose(w_s1, torch.einsum("nij,nj->ni", W[:, 24:, :4], x) + b[:, 24:])
    # settle-2 from h = 0 equals elman from h = 0
    w_e, _ = forward(W, b, x, torch.zeros_like(h), "elman")
    assert torch.allclose(w2, w_e)


def test_log1p_transforms_only_phi1_and_phi2():
    x = torch.tensor([[1e4, -3.0, -0.5, 0.7]], dtype=torch.float64)
    y = transform_inputs(x, "log1p")
    assert torch.allclose(y, torch.tensor([[np.log1p(1e4), -np.log1p(3.0), -0.5, 0.7]]))
    assert transform_inputs(x, "raw") is x


TRAINABLE = {
    "elman": 754,
    "sync": 58,
    "settle-1": 10,
    "settle-2": 178,
    "settle-3": 754,
    "settle-5": 754,
}


def _reached(mode: str, seeds=range(8)):
    """Union over random snapshots of the parameters with a non-zero one-step gradient:
    by autograd (the reference) and by the compiled kernel's update (W_out != W)."""
    cfg = ModelConfig(recurrence=mode)
    by_autograd = [np.zeros((26, 28), bool), np.zeros(26, bool)]
    by_kernel = [np.zeros((26, 28), bool), np.zeros(26, bool)]
    for seed in seeds:
        s = random_input(n=6, k=2, seed=100 + seed, spread=400)
        br, bv = bodies(s)
        x = activation_invariants(
            s.r, s.v, s.dest, br, bv, cfg.lambda1, cfg.lambda2, cfg.distance_floor, cfg.cutoff
        )
        _, gW, gb = gradients(s, transform_inputs(x, cfg.inputs), cfg)
        by_autograd[0] |= (gW != 0).any(0).numpy()
        by_autograd[1] |= (gb != 0).any(0).numpy()
        a = s.map_arrays(lambda t: t.numpy())
        out = step_arrays(a, dataclasses.replace(cfg, kernel="numba"))
        by_kernel[0] |= (out.W != a.W).any(0)
        by_kernel[1] |= (out.b != a.b).any(0)
    return by_autograd, by_kernel


@pytest.mark.parametrize("mode", list(TRAINABLE))
def test_trainable_parameters_of_each_recurrence_mode_are_what_autograd_reaches(mode):
    """sync trains 58 of 754, settle-1 10, settle-2 178; elman and settle-K >= 3 all 754."""
    k = ModelConfig(recurrence=mode).settle_steps
    W, b = trainable_mask(mode, k)
    assert trainable_parameters(mode, k) == int(W.sum() + b.sum()) == TRAINABLE[mode]
    by_autograd, by_kernel = _reached(mode)
    for got in (by_autograd, by_kernel):
        np.testing.assert_array_equal(got[0], W)
        np.testing.assert_array_equal(got[1], b)
