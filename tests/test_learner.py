import dataclasses
import math

import numpy as np
import pytest
import torch
from conftest import random_input

from bridge.core.config import ModelConfig
from bridge.model.invariants import activation_invariants
from bridge.model.learner import bodies, clip_gradients, gradients, loss_terms, step
from bridge.model.network import transform_inputs

MODES = ["elman", "sync", "settle-2"]


def _x_net(s, cfg):
    br, bv = bodies(s)
    x = activation_invariants(
        s.r, s.v, s.dest, br, bv, cfg.lambda1, cfg.lambda2, cfg.distance_floor
    )
    return transform_inputs(x, cfg.inputs)


def _one(s, a):
    """Particle a alone as the learner, every other particle a sensed body."""
    others = [i for i in range(s.r.shape[0]) if i != a]
    return type(s)(
        W=s.W[a : a + 1],
        b=s.b[a : a + 1],
        h=s.h[a : a + 1],
        r=s.r[a : a + 1],
        v=s.v[a : a + 1],
        heading=s.heading[a : a + 1],
        dest=s.dest[a : a + 1],
        sensed_r=torch.cat((s.r[others], s.sensed_r)),
        sensed_v=torch.cat((s.v[others], s.sensed_v)),
    )


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("order", [0, 1])
def test_batched_gradient_equals_each_particles_own_autograd(mode, order):
    cfg = ModelConfig(recurrence=mode, order=order)
    s = random_input(n=5, k=2, seed=3, spread=400)
    loss, gW, gb = gradients(s, _x_net(s, cfg), cfg)
    for a in range(5):
        one = _one(s, a)
        W = one.W.clone().requires_grad_(True)
        b = one.b.clone().requires_grad_(True)
        from bridge.model.learner import network_velocity

        u, _ = network_velocity(W, b, _x_net(one, cfg), one, cfg)
        H = loss_terms(u, one, cfg)[0, 0]
        H.backward()
        assert math.isclose(H.item(), loss[a, 0].item(), rel_tol=1e-12)
        assert torch.allclose(gW[a], W.grad[0], rtol=0, atol=1e-10 * max(1, W.grad.abs().max()))
        assert torch.allclose(gb[a], b.grad[0], rtol=0, atol=1e-10 * max(1, b.grad.abs().max()))


def test_loss_is_sum_of_its_terms_and_matches_formula():
    cfg = ModelConfig()
    s = random_input(n=3, seed=5)
    u = torch.tensor([[0.5, 0.2], [-0.3, 0.4], [0.1, -0.6]], dtype=torch.float64)
    t = loss_terms(u, s, cfg)
    assert torch.allclose(t[:, 0], t[:, 1:].sum(1))
    rho = s.r + 0.5 * (s.v + u)
    to = rho[0] - s.dest[0]
    phi0 = (u[0] @ to) / to.norm() + 1 / math.sqrt(1 - (u[0] @ u[0]).item())
    assert math.isclose(t[0, 1].item(), phi0.item(), rel_tol=1e-13)
    rho_b = s.r[1:] + s.v[1:]  # first-order estimates of the others
    d = (rho[0] - rho_b).norm(dim=1)
    assert math.isclose(t[0, 2].item(), (1e6 / d**3).sum().item(), rel_tol=1e-12)
    dv = u[0] - s.v[1:]
    phi2 = -(1e6 * ((dv * (rho[0] - rho_b)).sum(1)) / d**4).sum()
    assert math.isclose(t[0, 3].item(), phi2.item(), rel_tol=1e-12)


def _rot(a, th):
    c, s_ = math.cos(th), math.sin(th)
    return a @ torch.tensor([[c, -s_], [s_, c]], dtype=a.dtype).T


@pytest.mark.parametrize("mode", MODES)
def test_step_is_equivariant_under_rotation_translation_permutation(mode):
    cfg = ModelConfig(recurrence=mode)
    s = random_input(n=6, k=2, seed=11, spread=500)
    out = step(s, cfg)
    th, shift = 1.1, torch.tensor([-300.0, 4000.0], dtype=torch.float64)
    vecs = ("v", "heading", "sensed_v")
    moved = dataclasses.replace(
        s,
        **{k: _rot(getattr(s, k), th) for k in vecs},
        **{k: _rot(getattr(s, k), th) + shift for k in ("r", "dest", "sensed_r")},
    )
    o2 = step(moved, cfg)
    assert torch.allclose(o2.loss, out.loss, rtol=1e-10, atol=1e-12)
    assert torch.allclose(o2.inputs, out.inputs, rtol=1e-10, atol=1e-12)
    assert torch.allclose(o2.v_next, _rot(out.v_next, th), rtol=1e-9, atol=1e-12)
    assert torch.allclose(o2.r_next, _rot(out.r_next, th) + shift, rtol=1e-10, atol=1e-9)
    assert torch.allclose(o2.W, out.W, rtol=1e-9, atol=1e-12)
    p = torch.tensor([2, 5, 0, 1, 4, 3])
    perm = dataclasses.replace(
        s, **{k: getattr(s, k)[p] for k in ("W", "b", "h", "r", "v", "heading", "dest")}
    )
    o3 = step(perm, cfg)
    assert torch.allclose(o3.loss, out.loss[p], rtol=1e-12, atol=0)
    assert torch.allclose(o3.v_next, out.v_next[p], rtol=1e-12, atol=0)


def test_step_updates_parameters_by_eta_times_gradient_then_forwards_again():
    cfg = ModelConfig(eta=0.5)
    s = random_input(n=4, seed=2)
    _, gW, gb = gradients(s, _x_net(s, cfg), cfg)
    out = step(s, cfg)
    assert torch.allclose(out.W, s.W - 0.5 * gW, rtol=0, atol=1e-15)
    assert torch.allclose(out.b, s.b - 0.5 * gb, rtol=0, atol=1e-15)
    from bridge.model.learner import network_velocity

    v2, h2 = network_velocity(out.W, out.b, _x_net(s, cfg), s, cfg)
    assert torch.equal(v2, out.v_next) and torch.equal(h2, out.h)
    assert torch.allclose(out.r_next, s.r + 0.5 * (s.v + out.v_next))


def test_grad_clip_caps_each_particles_norm():
    g = torch.Generator().manual_seed(0)
    gW = torch.randn(3, 26, 28, generator=g, dtype=torch.float64)
    gb = torch.randn(3, 26, generator=g, dtype=torch.float64)
    gW[2] *= 1e-4
    gb[2] *= 1e-4
    cW, cb, norm = clip_gradients(gW, gb, 1.0)
    new = torch.sqrt((cW**2).sum((1, 2)) + (cb**2).sum(1))
    assert torch.allclose(new[:2], torch.ones(2, dtype=torch.float64))
    assert torch.allclose(cW[2], gW[2]) and norm[2] < 1


def test_no_nan_with_coincident_particles_or_on_destination():
    s = random_input(n=3, seed=4)
    r = s.r.clone()
    r[1] = r[0]
    v = s.v.clone()
    v[1] = v[0]
    dest = s.dest.clone()
    dest[2] = r[2]
    out = step(dataclasses.replace(s, r=r, v=v, dest=dest), ModelConfig())
    for a in (out.W, out.b, out.h, out.v_next, out.r_next, out.loss, out.inputs):
        assert torch.isfinite(a).all()


def test_float32_option_runs_and_stays_close_to_float64():
    s64 = random_input(n=4, seed=8)
    s32 = random_input(n=4, seed=8, dtype=torch.float32)
    o64 = step(s64, ModelConfig())
    o32 = step(s32, ModelConfig(dtype="float32"))
    assert o32.v_next.dtype == torch.float32
    assert np.allclose(o32.v_next.numpy(), o64.v_next.numpy(), atol=1e-4)
