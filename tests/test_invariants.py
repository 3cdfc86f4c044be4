import math

import numpy as np
import pytest
import torch
from conftest import random_input

from bridge.model.invariants import activation_invariants, all_pairs, pair_kernel


def _x(s, lam=1e6, floor=1e-3, extent=0.0):
    body_r = torch.cat((s.r, s.sensed_r))
    body_v = torch.cat((s.v, s.sensed_v))
    return activation_invariants(s.r, s.v, s.dest, body_r, body_v, lam, lam, floor, None, extent)


def _rotate(a, theta):
    c, s_ = math.cos(theta), math.sin(theta)
    R = torch.tensor([[c, -s_], [s_, c]], dtype=a.dtype)
    return a @ R.T


def test_pair_kernel_values():
    dr = torch.tensor([[3.0, 4.0]], dtype=torch.float64)
    dv = torch.tensor([[1.0, 0.0]], dtype=torch.float64)
    psi1, psi2 = pair_kernel(dr, dv, 1e-3)
    assert torch.allclose(psi1, torch.tensor([1 / 125.0], dtype=torch.float64))
    assert torch.allclose(psi2, torch.tensor([-3.0 / 625.0], dtype=torch.float64))


def test_size_aware_pair_kernel_values():
    """With extent c the gap |dr| - c replaces the distance: at |dr| = 5 + c, psi1 = 1/5^3;
    psi2 = -(dv.dr)/(|dr| gap^3); a gap closed below the floor is clamped to it."""
    for c in (0.5, 140.0):
        dr = torch.tensor([[3.0 * (1 + c / 5), 4.0 * (1 + c / 5)], [0.3, 0.0]], dtype=torch.float64)
        dv = torch.tensor([[1.0, 0.0], [1.0, 0.0]], dtype=torch.float64)
        psi1, psi2 = pair_kernel(dr, dv, 1e-3, c)
        assert math.isclose(psi1[0].item(), 1 / 125.0, rel_tol=1e-12)
        assert math.isclose(psi2[0].item(), -0.6 / 125.0, rel_tol=1e-12)  # dv.dr/|dr| = 3/5
        assert math.isclose(psi1[1].item(), 1e9, rel_tol=1e-12)  # centres 0.3 < c apart
        assert math.isclose(psi2[1].item(), -1e9, rel_tol=1e-12)


def test_all_pairs_excludes_self_and_matches_a_loop():
    s = random_input(n=5, k=3)
    body_r, body_v = torch.cat((s.r, s.sensed_r)), torch.cat((s.v, s.sensed_v))
    s1, s2 = all_pairs(s.r, s.v, body_r, body_v, 1e-3)
    for a in range(5):
        e1 = e2 = 0.0
        for b in range(8):
            if b == a:
                continue
            dr, dv = (s.r[a] - body_r[b]).numpy(), (s.v[a] - body_v[b]).numpy()
            d = np.hypot(*dr)
            e1 += 1 / d**3
            e2 += -(dv @ dr) / d**4
        assert math.isclose(s1[a].item(), e1, rel_tol=1e-12)
        assert math.isclose(s2[a].item(), e2, rel_tol=1e-12)


@pytest.mark.parametrize("extent", [0.0, 150.0])
def test_invariant_under_rotation_translation_and_galilean_boost(extent):
    s = random_input(n=7, k=2)
    x = _x(s, extent=extent)
    theta, shift = 0.7, torch.tensor([1234.5, -987.0], dtype=torch.float64)
    rot = type(s)(
        **{
            **s.__dict__,
            **{
                k: _rotate(getattr(s, k), theta)
                for k in ("r", "v", "heading", "dest", "sensed_r", "sensed_v")
            },
        }
    )
    assert torch.allclose(_x(rot, extent=extent), x, rtol=1e-11, atol=1e-12)
    moved = type(s)(
        **{**s.__dict__, "r": s.r + shift, "dest": s.dest + shift, "sensed_r": s.sensed_r + shift}
    )
    assert torch.allclose(_x(moved, extent=extent), x, rtol=1e-11, atol=1e-12)
    # phi1, phi2 depend on relative velocities only (phi3, phi4 use v w.r.t. the
    # destination's rest frame, V = 0, so they change under a boost by design)
    boost = torch.tensor([0.3, -0.2], dtype=torch.float64)
    boosted = type(s)(**{**s.__dict__, "v": s.v + boost, "sensed_v": s.sensed_v + boost})
    assert torch.allclose(_x(boosted, extent=extent)[:, :2], x[:, :2], rtol=1e-11, atol=1e-12)


def test_permutation_of_particles_permutes_invariants():
    s = random_input(n=6, k=2)
    x = _x(s)
    p = torch.tensor([3, 0, 5, 1, 4, 2])
    q = torch.tensor([1, 0])
    perm = type(s)(
        **{
            **s.__dict__,
            "r": s.r[p],
            "v": s.v[p],
            "dest": s.dest[p],
            "heading": s.heading[p],
            "sensed_r": s.sensed_r[q],
            "sensed_v": s.sensed_v[q],
        }
    )
    assert torch.allclose(_x(perm), x[p], rtol=1e-12, atol=0)


def test_coincident_particles_and_particle_on_destination_are_finite():
    s = random_input(n=3)
    r = s.r.clone()
    r[1] = r[0]
    dest = s.dest.clone()
    dest[2] = r[2]
    x = _x(type(s)(**{**s.__dict__, "r": r, "dest": dest}))
    assert torch.isfinite(x).all()
    assert x[2, 2] == 0.0  # phi3 on the destination


def test_sensed_body_enters_like_a_particle():
    s = random_input(n=2, k=1)
    x = _x(s)
    # the same body as a third learner: particle 0 and 1 see the same sums
    as_learner = type(s)(
        **{
            **s.__dict__,
            "r": torch.cat((s.r, s.sensed_r)),
            "v": torch.cat((s.v, s.sensed_v)),
            "dest": torch.cat((s.dest, s.dest[:1])),
            "heading": torch.cat((s.heading, s.heading[:1])),
            "sensed_r": s.sensed_r[:0],
            "sensed_v": s.sensed_v[:0],
        }
    )
    assert torch.allclose(_x(as_learner)[:2], x, rtol=1e-13, atol=0)
