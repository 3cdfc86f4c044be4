"""bridge.analysis.encounters: hand-made encounters with known answers (passing sides, steering,
collisions, time to collision, which passes count for the traffic rule)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bridge.analysis import encounters as E
from bridge.analysis import runs as A


def straight_pair(
    offset: float, gap: float = 1200.0, steps: int = 121, speed: float = 10.0, rotate: float = 0.0
):
    """Car 'a' east along y = 0 and car 'b' west along y = offset, meeting at t = 60
    (with ``speed`` 10 each: they close 20 per step); everything turned by ``rotate``."""
    t = np.arange(steps, dtype=float)
    ra = np.stack((-0.5 * gap + speed * t, np.zeros(steps)), 1)
    rb = np.stack((0.5 * gap - speed * t, np.full(steps, offset)), 1)
    ha, hb = np.tile([1.0, 0.0], (steps, 1)), np.tile([-1.0, 0.0], (steps, 1))
    c, s = np.cos(rotate), np.sin(rotate)
    R = np.array([[c, -s], [s, c]])
    r = np.concatenate((ra, rb)) @ R.T
    h = np.concatenate((ha, hb)) @ R.T
    return A.states_from_arrays(
        np.concatenate((t, t)), ["a"] * steps + ["b"] * steps, r, h, speed * h
    )


@pytest.mark.parametrize("rotate", [0.0, 1.0, -2.5])
def test_passing_on_the_right_and_left(rotate):
    # b on a's left (offset > 0): a keeps right; b, heading west, has a on its left too
    an = A.analyse(straight_pair(200.0, rotate=rotate))
    e = an.encounters.iloc[0]
    assert (e["side_a"], e["side_b"], bool(e["same_rule"])) == ("right", "right", True)
    assert e["min_distance"] == pytest.approx(200.0)
    assert e["t_closest"] == 60.0 and bool(e["complete"])
    assert an.metrics["collision_events"] == 0
    an = A.analyse(straight_pair(-200.0, rotate=rotate))
    e = an.encounters.iloc[0]
    assert (e["side_a"], e["side_b"], bool(e["same_rule"])) == ("left", "left", True)
    assert an.metrics["share_left"] == 1.0


def test_steering_before_contact():
    st = straight_pair(-100.0)
    a = st["id"] == "a"
    st.loc[a, "y"] = np.minimum(60.0, 60.0 * st.loc[a, "time"] / 50.0)  # a swerves left
    e = A.analyse(st).encounters.iloc[0]
    assert (e["side_a"], e["side_b"]) == ("left", "left")
    assert e["steer_a"] == "left" and e["steer_b"] == "straight" and not e["same_steer"]
    # in reach (d < 520) from t = 35 (a at y = 42) to closest approach at t = 60 (y = 60)
    assert e["swerve_a"] == pytest.approx(18.0)
    e = A.analyse(straight_pair(200.0)).encounters.iloc[0]
    assert (e["steer_a"], e["steer_b"]) == ("straight", "straight")


def test_opposite_rules_when_one_car_crosses_over():
    # a drives straight; b comes in on a's left, swerves across and passes on a's right
    st = straight_pair(200.0)
    b = st["id"] == "b"
    st.loc[b, "y"] = np.where(st.loc[b, "time"] < 50, 200.0, -200.0)
    # b kept right of a at closest approach -> a sees b on its right: a keeps left;
    # b (heading west) has a on its right: b keeps left too (both moved to their left).
    e = A.analyse(st).encounters.sort_values("min_distance").iloc[0]
    assert (e["side_a"], e["side_b"]) == ("left", "left")
    # a crossing pair where a goes north and b goes west, b passing ahead of a
    t = np.arange(101.0)
    ra = np.stack((np.zeros_like(t), -500 + 10 * t), 1)
    rb = np.stack((500 - 10 * t, np.full_like(t, 300.0)), 1)
    st = A.states_from_arrays(
        np.concatenate((t, t)),
        ["a"] * 101 + ["b"] * 101,
        np.concatenate((ra, rb)),
        np.concatenate((np.tile([0.0, 1.0], (101, 1)), np.tile([-1.0, 0.0], (101, 1)))),
        np.zeros((202, 2)),
    )
    e = A.analyse(st, reach=1000).encounters.iloc[0]
    # closest approach at t = 65: a at (0, 150), b at (-150, 300): b is ahead-left of a;
    # a is south-east of b, which heads west: a is on b's left as well
    assert e["t_closest"] == 65.0
    assert (e["side_a"], e["side_b"], bool(e["same_rule"])) == ("right", "right", True)


def test_nose_to_nose_stall_is_read_when_abreast():
    """Closest approach nose to nose with b slightly on a's left, then b slides over to
    a's right and they pass: a kept left (the pass), though at closest approach b was
    on its left."""
    t = np.arange(150.0)
    ax = np.where(t < 50, -560 + 10 * t, np.where(t < 70, -60.0, -60 + 10 * (t - 70)))
    # during the stall b backs off (60 -> 200) while sliding over, so the distance grows
    bx = np.where(t < 50, 560 - 10 * t, np.where(t < 70, 60 + 7 * (t - 50), 200 - 10 * (t - 70)))
    by = np.where(t < 50, 5.0, np.where(t < 70, 5.0 - (t - 50) * 155 / 20, -150.0))
    n = len(t)
    r = np.concatenate((np.stack((ax, np.zeros(n)), 1), np.stack((bx, by), 1)))
    h = np.concatenate((np.tile([1.0, 0.0], (n, 1)), np.tile([-1.0, 0.0], (n, 1))))
    st = A.states_from_arrays(np.concatenate((t, t)), ["a"] * n + ["b"] * n, r, h, 10 * h)
    e = A.analyse(st).encounters.iloc[0]
    assert e["t_closest"] == 50.0 and e["min_distance"] == pytest.approx(np.hypot(120, 5))
    assert (e["side_a_closest"], e["side_b_closest"]) == ("right", "right")
    assert (e["side_a"], e["side_b"]) == ("left", "left")
    assert bool(e["abreast_a"]) and bool(e["abreast_b"]) and bool(e["same_rule"])


def test_overlapping_pass_is_a_collision_with_a_side():
    an = A.analyse(straight_pair(100.0))  # closer than the width 140: the rectangles overlap
    e = an.encounters.iloc[0]
    assert (e["side_a"], e["side_b"]) == ("right", "right")
    assert an.metrics["collision_events"] == 1
    # overlapping while |dx| < 260 (their lengths) at 20 per step: frames 48..72 minus
    # the touching ends at exactly |dx| = 260 (t = 47 and t = 73 are not within)
    c = an.collisions.iloc[0]
    assert (c["t_start"], c["t_end"], c["pair_steps"]) == (48.0, 72.0, 25)
    assert e["overlap_steps"] == 25
    assert e["ttc_min"] == 0.0  # centres came within one width


def test_touching_at_a_corner_is_no_collision():
    # side by side at offset 140 = the width: edges touch for a whole pass -> no overlap
    an = A.analyse(straight_pair(140.0))
    assert an.metrics["collision_events"] == 0 and an.metrics["overlap_pair_steps"] == 0
    assert an.encounters.iloc[0]["side_a"] == "right"
    # one frame with exact corner contact: centres (0, 0) and (260, 140), both heading east
    st = A.states_from_arrays(
        [0.0, 0.0],
        ["a", "b"],
        [[0.0, 0.0], [260.0, 140.0]],
        [[1.0, 0.0], [1.0, 0.0]],
        [[1.0, 0.0], [1.0, 0.0]],
    )
    ps = E.pair_steps(st)
    assert len(ps) == 1 and not ps["overlap"].iloc[0]
    assert A.analyse(st).metrics["collision_events"] == 0
    # a hair closer in one direction: still apart (touching an edge's line); in both: overlap
    st.loc[1, "y"] = 139.999
    assert not E.pair_steps(st)["overlap"].iloc[0]
    st.loc[1, "x"] = 259.999
    assert E.pair_steps(st)["overlap"].iloc[0]


def test_dead_centre_is_side_none():
    e = A.analyse(straight_pair(0.0)).encounters.iloc[0]
    assert (e["side_a"], e["side_b"], bool(e["same_rule"])) == ("none", "none", False)


def test_time_to_collision():
    p = np.array([[1000.0, 0.0], [1000.0, 0.0], [100.0, 0.0], [0.0, 500.0]])
    w = np.array([[-2.0, 0.0], [2.0, 0.0], [-1.0, 0.0], [0.0, 0.0]])
    np.testing.assert_allclose(E.time_to_collision(p, w, 140.0), [430.0, np.inf, 0.0, np.inf])


def test_passes_farther_than_one_car_length_are_counted():
    # 300 apart (> the car length 260, < the reach 520): not a close encounter, still a pass
    m = A.analyse(straight_pair(-300.0)).metrics
    assert m["close_encounters"] == 0 and math.isnan(m["share_left"])
    assert m["rule_passes"] == 2 and m["rule_share_left"] == 1.0  # both keep left
    # an encounter cut off by the record is no pass
    st = straight_pair(-300.0)
    assert A.analyse(st[st["time"] <= 60]).metrics["rule_passes"] == 0


def test_a_turn_away_is_no_pass():
    # b comes within reach and turns back before it is abreast of a
    st = straight_pair(-300.0)
    b = (st["id"] == "b") & (st["time"] > 40)
    st.loc[b, "x"] = 200.0 + 20.0 * (st.loc[b, "time"] - 40)  # back east, faster than a
    enc = A.analyse(st).encounters
    assert len(enc) == 1 and not enc["abreast_a"].iloc[0]
    assert len(E.passes(enc)) == 0
