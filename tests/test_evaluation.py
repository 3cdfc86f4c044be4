"""The comparison metrics: time to contact, near misses, trip and path ratios, deadlock."""

import math

import numpy as np

from bridge.core.config import ModelConfig, PolicyConfig, RunConfig, WorldConfig
from bridge.policies.base import CRUISE
from bridge.sim.evaluation import DEADLOCK_STEPS, TTC_THRESHOLD, Evaluation, time_to_contact
from bridge.sim.layout import Layout
from bridge.sim.presets import get_preset
from bridge.sim.standalone import kinematic_world


def test_time_to_contact_by_hand():
    dr = np.array([[1000.0, 0.0], [1000.0, 0.0], [100.0, 0.0], [0.0, 500.0], [1000.0, 100.0]])
    dv = np.array([[-2.0, 0.0], [2.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [-1.0, 0.0]])
    reach = np.full(5, 200.0)
    t = time_to_contact(dr, dv, reach)
    assert t[0] == 400.0  # closing 800 at 2 per step
    assert t[1] == math.inf and t[2] == 0.0  # separating; already within reach
    assert t[3] == math.inf  # passes 500 away
    # |(1000 - s, 100)| = 200: s = 1000 - sqrt(200^2 - 100^2)
    assert abs(t[4] - (1000 - math.sqrt(30000))) < 1e-9


def evaluated(layout, policy, steps, n=None):
    cfg = RunConfig(
        world=WorldConfig(n=n or len(layout), size=5000), seed=0, policy=PolicyConfig(policy)
    )
    c = kinematic_world(cfg, initial=layout, evaluate=True)
    c.run(steps)
    c.close()
    return c.summary()


def test_straight_trips_are_free_flow():
    lay = Layout(
        [[0.0, 0.0], [0.0, 1000.0]],
        [[1.0, 0.0], [1.0, 0.0]],
        [[3000.0, 0.0], [0.0, 3000.0]],
        on_arrival="leave",
    )
    s = evaluated(lay, "straight", 6000)
    # independent: a straight car needs ceil((d - 130) / cruise) steps for a trip of d
    taken = [math.ceil((d - 130) / CRUISE) for d in (3000.0, 2000.0)]
    want = np.mean([t / ((d - 130) / CRUISE) for t, d in zip(taken, (3000.0, 2000.0), strict=True)])
    assert abs(s["trip_time_ratio"] - want) < 1e-12 and abs(s["path_length_ratio"] - 1) < 1e-3
    assert s["all_arrived_step"] == max(taken)
    assert abs(s["first_free_flow_steps"] - 2870 / CRUISE) < 1e-9
    assert s["deadlock_events"] == 0 and s["near_miss_events"] == 0


def test_orca_head_on_stalls_and_is_reported_as_deadlock():
    p = get_preset("head-on")
    layout, _ = p.place(ModelConfig(), 0)
    s = evaluated(layout, "orca", 1200 + DEADLOCK_STEPS)
    assert s["collision_events"] == 0  # "0 collisions" ...
    assert s["deadlocked_bodies"] == 2 and s["deadlocked_at_end"] == 2  # ... but stuck
    assert s["arrivals"] == 0


def test_a_near_miss_is_counted_once_per_approach():
    # two straight cars on parallel lanes 200 apart: discs of radius 147.6 touch in passing
    lay = Layout(
        [[0.0, 0.0], [3000.0, 200.0]],
        [[1.0, 0.0], [-1.0, 0.0]],
        [[6000.0, 0.0], [-3000.0, 200.0]],
        on_arrival="leave",
    )
    s = evaluated(lay, "straight", 4000)
    assert s["collision_events"] == 0 and s["near_miss_events"] == 1
    # TTC < 50 from when the gap along x closes to within reach + 2 * 0.5636 * 50; until
    # the discs touch (TTC 0 stays a near miss while not overlapping)
    reach = math.sqrt((2 * 0.5 * math.hypot(260, 140)) ** 2 - 200**2)
    lo = (3000 - reach - 2 * CRUISE * TTC_THRESHOLD) / (2 * CRUISE)
    hi = (3000 + reach) / (2 * CRUISE)
    assert abs(s["near_miss_pair_steps"] - (hi - lo)) <= 3


def test_trip_and_path_ratios_are_exact_means_and_their_state_survives_a_checkpoint():
    import json

    from bridge.sim.evaluation import Evaluation

    lay = Layout(
        [[0.0, 0.0], [0.0, 1000.0]],
        [[1.0, 0.0], [1.0, 0.0]],
        [[3000.0, 0.0], [0.0, 3000.0]],
        on_arrival="leave",
    )
    cfg = RunConfig(world=WorldConfig(n=2, size=5000), seed=0, policy=PolicyConfig("straight"))
    c = kinematic_world(cfg, initial=lay, evaluate=True)
    c.run(6000)
    ev = c.evaluation
    state = json.loads(json.dumps(ev.state()))
    again = Evaluation(ev.eps, ev.cruise, ev.arrival_radius, ev.car_length)
    again.restore(state)
    assert json.dumps(again.summary(), sort_keys=True) == json.dumps(ev.summary(), sort_keys=True)
    # a checkpoint written when the ratios were lists of every trip's ratio
    taken = [math.ceil((d - 130) / CRUISE) for d in (3000.0, 2000.0)]
    ratios = [t / ((d - 130) / CRUISE) for t, d in zip(taken, (3000.0, 2000.0), strict=True)]
    old = dict(state, trip_ratios=ratios, path_ratios=[1.0, 1.0])
    again.restore(old)
    assert again.summary()["trip_time_ratio"] == math.fsum(ratios) / 2
    assert again.summary()["path_length_ratio"] == 1.0
    c.close()


def test_a_destination_drawn_within_reach_enters_no_trip_ratio():
    """A redraw within the arrival radius (free-flow time 0) once made the mean ratio ~1e9
    (seen on the polygon at 10^4 steps); only the other trip counts."""
    from bridge.sim.evaluation import Evaluation

    ev = Evaluation(1.0, CRUISE, 130.0, 260.0)
    one = lambda a: np.array([a], float)  # noqa: E731
    for step, (r, r_next, dest, arrived) in enumerate(
        [
            ([0.0, 0.0], [0.5, 0.0], [50.0, 0.0], True),  # drawn 50 away: arrives at once
            ([0.5, 0.0], [1.0, 0.0], [1000.5, 0.0], False),
            ([1.0, 0.0], [900.0, 0.0], [1000.5, 0.0], True),  # 2 steps for 1000 - 130
        ]
    ):
        bodies = (
            np.array(["a"]),
            one(r),
            np.zeros((1, 2)),
            one([1.0, 0.0]),
            one(260.0),
            one(140.0),
            np.array([True]),
        )
        ev.update(
            step,
            ["a"],
            [0 if step == 0 else 1],
            one(r),
            one(r_next),
            one(dest),
            np.array([arrived]),
            bodies,
        )
    s = ev.summary()
    assert s["trip_time_ratio"] == 2 / ((1000.0 - 130.0) / CRUISE)
    assert s["path_length_ratio"] == (0.5 + 899.0) / (1000.0 - 130.0)


def _bodies(r, v, driven):
    """Two 260 x 140 bodies heading along their velocities' x, in Evaluation's tuple."""
    r, v = np.asarray(r, float), np.asarray(v, float)
    h = np.array([[1.0, 0.0], [-1.0, 0.0]])
    return (np.array(["a", "b"]), r, v, h, np.full(2, 260.0), np.full(2, 140.0), driven)


def test_a_driven_car_meeting_a_sensed_car_head_on_is_a_near_miss():
    """Near misses need one driven body in the pair, not two: a car meeting a body it
    only senses (a SUMO car, another policy's) counts."""
    ev = Evaluation(eps=1.0, cruise=CRUISE, arrival_radius=130.0, car_length=260.0)
    # head on along parallel lines 200 apart (no overlap), 300 apart along them, closing at
    # 2 a step: the discs (radius 147.6 each) touch in (300 - sqrt(295.3^2 - 200^2)) / 2
    # = 41 steps, under TTC_THRESHOLD
    r, v = [[0.0, 0.0], [300.0, 200.0]], [[1.0, 0.0], [-1.0, 0.0]]
    one = np.array([True, False])
    ev.update(0, ["a"], [0], np.array(r[:1]), np.array(r[:1]), np.array([[5e3, 0.0]]), [False],
              _bodies(r, v, one))  # fmt: skip
    assert ev.near_events == 1 and ev.near_pair_steps == 1
    none = Evaluation(eps=1.0, cruise=CRUISE, arrival_radius=130.0, car_length=260.0)
    none.update(0, [], [], np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2)), [],
                _bodies(r, v, np.array([False, False])))  # fmt: skip
    assert none.near_events == 0  # two sensed bodies: not the run's business
