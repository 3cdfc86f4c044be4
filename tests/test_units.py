"""Round trips of every model <-> SUMO conversion in bridge/core/units.py."""

import math

import numpy as np
import pytest

from bridge.core.units import (
    Scale,
    angle_to_heading,
    centre_to_front,
    from_metres,
    from_mps,
    front_to_centre,
    heading_to_angle,
    model_to_sumo,
    sumo_to_model,
    to_metres,
    to_mps,
)


def random_state(n=1000, seed=0):
    rng = np.random.default_rng(seed)
    r = rng.uniform(-1000, 6000, (n, 2))
    a = rng.uniform(0, 2 * np.pi, n)
    h = np.stack((np.cos(a), np.sin(a)), 1)
    v = h * rng.uniform(0.0, 1.0, (n, 1))
    return r, v, h


def test_scale_of_the_paper_world():
    s = Scale.sumo(0.2, 0.1)
    assert s.metres == 0.02 and s.seconds == 0.1
    # Lengths written in metres land on the model's round numbers exactly.
    assert 5.2 / s.metres == 260.0 and 2.8 / s.metres == 140.0 and 100 / s.metres == 5000.0
    assert np.isclose(s.speed, 0.2)  # v_max = 1 model unit per step is maxSpeed
    realistic = Scale.sumo(10.0, 0.1)
    assert realistic.metres == 1.0 and np.isclose(realistic.speed, 10.0)
    half = Scale.sumo(0.2, 0.1, eps=0.5)
    assert half.seconds == 0.2 and np.isclose(half.metres, 0.04)


@pytest.mark.parametrize("scale", [Scale.sumo(0.2, 0.1), Scale.sumo(10.0, 0.1), Scale(3.7, 0.3)])
def test_length_and_speed_round_trips(scale):
    x = np.random.default_rng(1).uniform(-1e4, 1e4, 1000)
    assert np.allclose(from_metres(to_metres(x, scale), scale), x, rtol=1e-15, atol=0)
    assert np.allclose(from_mps(to_mps(x, scale), scale), x, rtol=1e-15, atol=0)


def test_navigational_angles():
    east, north, west, south = ((1, 0), (0, 1), (-1, 0), (0, -1))
    assert np.allclose(heading_to_angle(np.array([north, east, south, west])), [0, 90, 180, 270])
    assert np.allclose(
        angle_to_heading(np.array([0.0, 90.0, 180.0, 270.0, -90.0])),
        [north, east, south, west, west],
        atol=1e-15,
    )
    a = heading_to_angle(random_state()[2])
    assert a.min() >= 0 and a.max() < 360


def test_heading_angle_round_trip():
    _, _, h = random_state()
    assert np.allclose(angle_to_heading(heading_to_angle(h)), h, rtol=0, atol=2e-16 * 8)
    a = np.random.default_rng(2).uniform(0, 360, 1000)
    back = heading_to_angle(angle_to_heading(a))
    assert np.allclose((back - a + 180) % 360 - 180, 0, atol=1e-12)


def test_front_bumper_is_half_a_length_ahead():
    r, _, h = random_state()
    length = np.full(len(r), 260.0)
    front = centre_to_front(r, h, length)
    assert np.allclose(np.hypot(*(front - r).T), 130.0)
    assert np.allclose(((front - r) * h).sum(1), 130.0)
    assert np.allclose(front_to_centre(front, h, length), r, rtol=0, atol=1e-12)


@pytest.mark.parametrize("scale", [Scale.sumo(0.2, 0.1), Scale.sumo(10.0, 0.1)])
def test_model_sumo_round_trip(scale):
    r, v, h = random_state()
    length_m = np.full(len(r), 5.2)
    width_m = np.full(len(r), 2.8)
    front, angle, speed = model_to_sumo(r, v, h, length_m, scale)
    assert front.shape == (len(r), 2) and angle.shape == speed.shape == (len(r),)
    assert np.allclose(speed, np.hypot(*v.T) * scale.speed)
    r2, v2, h2, length, width = sumo_to_model(front, angle, speed, length_m, width_m, scale)
    # Round-off only: a few ulps of the coordinates (which reach 6000 units).
    assert np.abs(r2 - r).max() < 1e-11
    assert np.abs(v2 - v).max() < 1e-14
    assert np.abs(h2 - h).max() < 1e-14
    assert np.allclose(length, 5.2 / scale.metres) and np.allclose(width, 2.8 / scale.metres)


def test_velocity_is_speed_along_the_heading():
    front = np.array([[10.0, 20.0]])
    one = np.ones(1)
    r, v, h, length, _ = sumo_to_model(
        front, 90 * one, 0.1 * one, 5.2 * one, 2.8 * one, Scale.sumo(0.2, 0.1)
    )
    assert np.allclose(h, [[1.0, 0.0]]) and np.allclose(v, [[0.5, 0.0]])
    assert np.allclose(r, [[(10.0 - 2.6) / 0.02, 20.0 / 0.02]]) and np.allclose(length, 260)


def test_at_rest_keeps_the_heading():
    h = np.array([[0.6, -0.8]])
    _, angle, speed = model_to_sumo(np.zeros((1, 2)), np.zeros((1, 2)), h, [5.0], Scale())
    assert speed[0] == 0.0
    _, v, h2, _, _ = sumo_to_model(np.zeros((1, 2)), angle, speed, [5.0], [2.0], Scale())
    assert np.allclose(h2, h) and np.all(v == 0)


@pytest.mark.parametrize("scale", [Scale.sumo(0.2, 0.1), Scale.sumo(10.0, 0.1), Scale(3.7, 0.3)])
def test_the_compound_conversions_give_the_bits_of_the_elementary_ones(scale):
    """model_to_sumo and sumo_to_model are the elementary conversions composed (compiled,
    one pass); a run's trace depends on every bit (same seed, same trace), so they must
    agree with them exactly, not to round-off."""
    r, v, h = random_state(n=100_000, seed=3)
    h[:7] = [
        [0.0, 1.0],
        [0.0, -1.0],
        [1.0, 0.0],
        [-1.0, 0.0],
        [-0.0, 1.0],
        [-1e-300, 1.0],
        [0.6, -0.8],
    ]
    h[7], r[8], v[9] = np.nan, np.inf, -np.inf  # (a diverged state converts alike)
    length_m = np.random.default_rng(4).uniform(0.2, 20.0, len(r))
    width_m = np.random.default_rng(5).uniform(0.2, 3.0, len(r))
    front, angle, speed = model_to_sumo(r, v, h, length_m, scale)
    np.testing.assert_array_equal(front, centre_to_front(to_metres(r, scale), h, length_m))
    # both call libm's atan2 (numpy's vectorised arctan2, SVML on AVX-512 CPUs, can
    # differ from it by an ulp): the elementary formula, written here with math.atan2
    libm = np.degrees([math.atan2(x, y) for x, y in h])
    np.testing.assert_array_equal(angle, np.where(libm < 0.0, libm + 360.0, libm))
    np.testing.assert_array_equal(angle, heading_to_angle(h))
    np.testing.assert_array_equal(speed, to_mps(np.hypot(v[:, 0], v[:, 1]), scale))
    got = sumo_to_model(front, angle, speed, length_m, width_m, scale)
    heading = angle_to_heading(angle)
    want = (
        from_metres(front_to_centre(front, heading, length_m), scale),
        from_mps(speed, scale)[:, None] * heading,
        heading,
        from_metres(length_m, scale),
        from_metres(width_m, scale),
    )
    for a, b in zip(got, want, strict=True):
        np.testing.assert_array_equal(a, b)
