import torch

from bridge.model.kinematics import estimate_others, heading_of, integrate

T = lambda *a: torch.tensor(a, dtype=torch.float64)  # noqa: E731


def test_trapezoid_position_update():
    r = integrate(T([1.0, 2.0]), T([0.0, 1.0]), T([1.0, 1.0]), 2.0)
    assert torch.equal(r, T([2.0, 4.0]))


def test_heading_follows_velocity_and_is_kept_at_rest():
    v = T([3.0, 4.0], [0.0, 0.0])
    prev = T([1.0, 0.0], [0.0, -1.0])
    assert torch.allclose(heading_of(v, prev), T([0.6, 0.8], [0.0, -1.0]))


def test_estimates_of_others():
    r, v = T([1.0, 1.0]), T([0.5, -0.5])
    assert torch.equal(estimate_others(r, v, 2.0, 1)[0], T([2.0, 0.0]))
    rho0, u0 = estimate_others(r, v, 2.0, 0)
    assert torch.equal(rho0, r) and torch.equal(u0, v)
