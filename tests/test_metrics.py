import json
import math

import numpy as np

from bridge.model.contacts import PERSON_PREFIX, CollisionCounter, contacts, rectangles_overlap
from bridge.model.metrics import ExactSum, RunMetrics, exponential, fit_decay, fit_tau

E = np.array([[1.0, 0.0]])
N = np.array([[0.0, 1.0]])


def _ov(cb, hb=E, ca=(0.0, 0.0), ha=E):
    return bool(rectangles_overlap(np.array([ca]), ha, 260, 140, np.array([cb]), hb, 260, 140)[0])


def test_separating_axis_cases():
    assert _ov((200.0, 0.0))  # nose to tail, overlapping
    assert not _ov((261.0, 0.0))
    assert not _ov((260.0, 0.0))  # touching edges is not an overlap
    assert _ov((0.0, 139.0)) and not _ov((0.0, 141.0))
    assert not _ov((260.0, 140.0))  # touching at a corner
    # a car rotated 45 deg near a corner: its tip reaches in along the diagonal
    d = np.array([[1.0, 1.0]]) / math.sqrt(2)
    assert _ov((130 + 140, 70 + 30), d)
    assert not _ov((130 + 200, 70 + 110), d)
    assert _ov((0.0, 199.0), N) and not _ov((0.0, 201.0), N)


def _brute_pairs(c, h, L, W):
    """Every overlapping pair i < j by testing all pairs: ``[q, 2]``."""
    i, j = np.triu_indices(len(c), 1)
    hit = rectangles_overlap(c[i], h[i], L[i], W[i], c[j], h[j], L[j], W[j])
    return np.stack((i[hit], j[hit]), 1)


def test_contact_pairs_match_brute_force():
    rng = np.random.default_rng(0)
    c = rng.uniform(0, 2000, (120, 2))
    a = rng.uniform(0, 2 * np.pi, 120)
    h = np.stack((np.cos(a), np.sin(a)), 1)
    L, W = np.full(120, 260.0), np.full(120, 140.0)
    got = {tuple(p) for p in contacts(c, h, L, W)[0].tolist()}
    want = {tuple(p) for p in _brute_pairs(c, h, L, W).tolist()}
    assert got == want and got


def test_collision_events_count_starts_of_overlap():
    cc = CollisionCounter()
    ids = np.array(["a", "b", "s"])
    learner = np.array([True, True, False])
    h = np.repeat(E, 3, 0)
    L, W = np.full(3, 260.0), np.full(3, 140.0)
    for xb in (400, 200, 100, 400, 200):  # overlap, overlap, apart, overlap again
        cc.update(ids, learner, np.array([[0, 0], [xb, 0], [0, 5000.0]]), h, L, W)
    assert (cc.events, cc.pair_steps) == (2, 3)
    cc.update(ids, learner, np.array([[0, 0], [400, 0], [0, 100.0]]), h, L, W)
    assert (cc.sensed_events, cc.sensed_pair_steps, cc.events) == (1, 1, 2)
    assert cc.min_distance == 100.0
    again = CollisionCounter.from_state(cc.state())
    assert again == cc


def test_fit_tau_recovers_a_known_decay():
    t = np.arange(1000.0)
    y = exponential(t, 0.6, 87.0, 0.65) + np.random.default_rng(0).normal(0, 1e-3, 1000)
    assert abs(fit_tau(y) - 87.0) < 2.0
    assert math.isnan(fit_tau(y[:5]))


def test_run_metrics_summary_and_state_round_trip():
    m = RunMetrics()
    for k in range(1200):
        arrived = np.array([k == 10, False])
        m.record_step(["a", "b"], np.full((2, 4), 1.0 + (k >= 1000)), arrived, np.array([11, 0]))
    s = m.summary()
    assert s["arrivals"] == 1 and s["share_arrived"] == 0.5 and s["mean_trip_time"] == 11
    assert s["loss_plateau"] == 2.0 and s["particle_steps"] == 2400
    again = RunMetrics.from_state(m.state()).summary()
    assert json.dumps(again, sort_keys=True) == json.dumps(s, sort_keys=True)


def test_spawn_overlaps_are_counted_apart_while_their_first_overlap_lasts():
    """a-b overlap at the first counted step (2 steps, part, meet again: a new event that
    is not a spawn overlap); b-c start to overlap at step 2 (not spawn); a-s (sensed) at
    the first step is no learner pair. Counts by hand, across a JSON resume."""
    ids = np.array(["a", "b", "c", "s"])
    learner = np.array([True, True, True, False])
    h, L, W = np.repeat(E, 4, 0), np.full(4, 260.0), np.full(4, 140.0)
    xs = [  # x of a, b, c, s per step (all on y = 0 except c and s where noted)
        ([0, 200, 5000, 100], [0, 0, 0, 0]),  # a-b, a-s, b-s overlap (spawn: a-b only)
        ([0, 200, 300, 5000], [0, 0, 0, 0]),  # a-b goes on; b-c starts
        ([0, 900, 1000, 5000], [0, 0, 0, 0]),  # a-b parted; b-c goes on
        ([0, 200, 5000, 5000], [0, 0, 0, 0]),  # a-b again: an event after spawn
    ]
    cc = CollisionCounter()
    for k, (x, y) in enumerate(xs):
        if k == 2:
            cc = CollisionCounter.from_state(json.loads(json.dumps(cc.state())))
        cc.update(ids, learner, np.array([x, y], float).T, h, L, W)
    assert (cc.events, cc.pair_steps) == (3, 5)  # a-b twice, b-c; 2 + 2 + 1 pair-steps
    assert (cc.spawn_events, cc.spawn_pair_steps) == (1, 2)
    s = RunMetrics(collisions=cc, particle_steps=12).summary()
    assert (s["spawn_overlaps"], s["collision_events_after_spawn"]) == (1, 2)
    assert s["overlap_pair_steps_after_spawn"] == 3
    assert s["collision_events_after_spawn_per_1000"] == 2 * 1000 / 12


def test_collision_overlap_goes_on_across_a_change_of_bodies_and_a_resume():
    cc = CollisionCounter()
    h, L, W = np.repeat(E, 3, 0), np.full(3, 260.0), np.full(3, 140.0)
    cc.update(
        np.array(["a", "b"]),
        np.array([True, True]),
        np.array([[0, 0], [200, 0.0]]),
        h[:2],
        L[:2],
        W[:2],
    )
    # another car joins, in between in the order: a-b goes on overlapping, no new event
    ids = np.array(["a", "c", "b"])
    centres = np.array([[0, 0], [0, 3000], [200, 0.0]])
    cc.update(ids, np.ones(3, bool), centres, h, L, W)
    assert (cc.events, cc.pair_steps) == (1, 2)
    assert cc.overlapping == {("a", "b")}
    again = CollisionCounter.from_state(json.loads(json.dumps(cc.state())))
    for c in (cc, again):
        c.update(ids, np.ones(3, bool), centres, h, L, W)  # the same bodies: indices only
    assert again == cc and (cc.events, cc.pair_steps) == (1, 3)
    centres[1] = (100, 0)  # c drives into both: two new events
    cc.update(ids, np.ones(3, bool), centres, h, L, W)
    assert (cc.events, cc.pair_steps) == (3, 6)
    assert cc.overlapping == {("a", "b"), ("a", "c"), ("b", "c")}


def test_collision_counter_matches_a_plain_set_count_with_many_cars_joining_and_leaving():
    rng = np.random.default_rng(3)
    p = 100  # above SMALL: candidates from the cell list
    ids = np.array([f"c{k}" for k in range(p)], dtype=object)
    learner = rng.random(p) < 0.8
    c = rng.uniform(0, 1500, (p, 2))
    a = rng.uniform(0, 2 * np.pi, p)
    L, W = np.full(p, 260.0), np.full(p, 140.0)
    cc, before, events, steps = CollisionCounter(), set(), [0, 0], [0, 0]
    for t in range(40):
        c += rng.normal(0, 40, c.shape)
        a += rng.normal(0, 0.2, p)
        keep = rng.random(p) > 0.05 if t % 7 == 3 else np.ones(p, bool)  # some leave
        order = np.flatnonzero(keep)  # the same bodies in the same order: indices only
        if t % 5 == 0:
            order = rng.permutation(order)  # the same bodies reordered: by id
        i_, l_, c_, a_ = ids[order], learner[order], c[order], a[order]
        h = np.stack((np.cos(a_), np.sin(a_)), 1)
        cc.update(i_, l_, c_, h, L[order], W[order])
        now = set()
        for i, j in _brute_pairs(c_, h, L[order], W[order]).tolist():
            if l_[i] or l_[j]:
                key = tuple(sorted((i_[i], i_[j])))
                now.add(key)
                both = int(not (l_[i] and l_[j]))
                steps[both] += 1
                events[both] += key not in before
        before = now
        assert cc.overlapping == now
    assert [cc.events, cc.sensed_events] == events and events[0] > 5 and events[1] > 5
    assert [cc.pair_steps, cc.sensed_pair_steps] == steps


def test_collisions_with_persons_are_counted_apart_from_vehicles():
    """Learner a meets a SUMO car (steps 1-2: one event, two pair-steps) and a person
    (steps 2-3, and again at step 5: two events, three pair-steps)."""
    cc = CollisionCounter()
    ids = np.array(["a", "car", PERSON_PREFIX + "car"], dtype=object)  # same SUMO id
    learner = np.array([True, False, False])
    h = np.repeat(E, 3, 0)
    L, W = np.array([260.0, 260.0, 50.0]), np.array([140.0, 140.0, 50.0])
    far = 5000.0
    for car_x, person_x in ((far, -far), (100, -far), (100, 0), (far, 0), (far, -far), (far, 0)):
        cc.update(ids, learner, np.array([[0, 0], [car_x, 0], [person_x, 0.0]]), h, L, W)
    assert (cc.sensed_events, cc.sensed_pair_steps) == (3, 5)
    assert (cc.person_events, cc.person_pair_steps) == (2, 3)
    assert CollisionCounter.from_state(cc.state()) == cc
    m = RunMetrics(collisions=cc).summary()
    assert (m["vehicle_collision_events"], m["person_collision_events"]) == (1, 2)
    assert (m["vehicle_overlap_pair_steps"], m["person_overlap_pair_steps"]) == (2, 3)


def test_tau_is_no_fit_where_the_exponential_does_not_describe_the_decay():
    t = np.arange(1000.0)
    rng = np.random.default_rng(1)
    good = fit_decay(exponential(t, 0.6, 40.0, 0.65) + rng.normal(0, 1e-3, 1000))
    assert good.ok and abs(good.tau - 40) < 1 and good.r2 > 0.99 and good.reason == ""
    # a straight line: the fit's tau runs off far beyond the window
    line = fit_decay(1.0 - 1e-4 * t)
    assert not line.ok and "not resolved within 1000 steps" in line.reason
    assert math.isnan(fit_tau(1.0 - 1e-4 * t))
    # noise around a constant: whatever tau the fit finds, it explains nothing
    noise = fit_decay(0.9 + rng.normal(0, 0.01, 1000))
    assert not noise.ok
    s = RunMetrics.from_mean_loss([[y, 0, 0, 0] for y in 1.0 - 1e-4 * t]).summary()
    assert math.isnan(s["tau"]) and s["tau_fit"].startswith("no fit: tau = ")


def _history(steps: int, seed: int = 0) -> np.ndarray:
    """A mean-loss history ``[steps, 4]``: a decay to a noisy plateau (tau = 60 steps)."""
    t = np.arange(steps, dtype=np.float64)
    rng = np.random.default_rng(seed)
    h = exponential(t, 0.5, 60.0, 0.7) + rng.normal(0, 1e-3, steps)
    return np.column_stack([h, 0.1 * h, 0.2 * h, 0.3 * h])


def test_summary_of_the_o1_state_is_the_whole_history_s_summary():
    """Computed here from the whole history: the fit of its first 1000 steps, the exact
    mean of H after them (math.fsum), the first and last rows, the mean trip time."""
    h = _history(3000)
    m = RunMetrics()
    trips = []
    for k, row in enumerate(h):
        arrived = np.array([k % 7 == 3, k % 11 == 5])
        trip = np.array([k % 13 + 1, k % 17 + 2])
        trips += trip[arrived].tolist()
        m.record_step(np.array(["a", "b"]), np.repeat(row[None], 2, 0), arrived, trip)
        assert m.last_trips == trip[arrived].tolist()
    s = m.summary()
    want = fit_decay(h[:1000, 0])
    assert want.ok and s["tau"] == want.tau and s["tau_r2"] == want.r2
    assert s["loss_plateau"] == math.fsum(h[1000:, 0]) / 2000
    assert abs(s["loss_plateau"] - h[1000:, 0].mean()) < 1e-15
    assert s["loss_initial"] == h[0, 0] and s["loss_final"] == h[-1, 0]
    assert s["steps"] == 3000 and s["arrivals"] == len(trips)
    assert s["mean_trip_time"] == float(np.mean(trips))
    assert m.head == h[:1000, 0].tolist()


def test_run_metrics_state_does_not_grow_with_the_run_s_length():
    sizes = []
    for steps in (1500, 15000):
        m = RunMetrics.from_mean_loss(_history(steps))
        again = RunMetrics.from_state(json.loads(json.dumps(m.state())))
        assert again == m and again.summary()["loss_plateau"] == m.summary()["loss_plateau"]
        sizes.append(len(json.dumps(m.state())))
    # the history alone would add ~80 bytes per step: 10^6 bytes between the two
    assert abs(sizes[1] - sizes[0]) < 200, sizes


def test_a_state_written_with_the_whole_history_restores_to_the_same_summary():
    h = _history(1500)
    new = RunMetrics.from_mean_loss(h)
    new.arrivals, new.trip_steps = 3, 4 + 5 + 9
    old = {
        "mean_loss": h.tolist(),
        "trip_times": [4, 5, 9],
        "particle_steps": 0,
        "arrivals": 3,
        "arrived_ids": [],
        "seen_ids": [],
        "collisions": new.collisions.state(),
    }
    got, want = RunMetrics.from_state(old).summary(), new.summary()
    assert json.dumps(got, sort_keys=True) == json.dumps(want, sort_keys=True)
    assert got["mean_trip_time"] == 6.0 and got["loss_plateau"] == math.fsum(h[1000:, 0]) / 500


def test_exact_sum_is_the_correctly_rounded_sum_and_survives_json():
    rng = np.random.default_rng(3)
    x = np.concatenate(
        [rng.normal(0, 1, 5000) * 10.0 ** rng.integers(-20, 20, 5000), [1e100, 1.0, -1e100]]
    )
    acc = ExactSum()
    for v in x:
        acc.add(v)
    assert acc.total == math.fsum(x) and acc.count == len(x)
    assert acc.mean() == math.fsum(x) / len(x)
    assert len(acc.partials) < 50
    again = ExactSum.from_state(json.loads(json.dumps(acc.state())))
    again.add(0.5), acc.add(0.5)
    assert again == acc and again.total == math.fsum([*x, 0.5])
    nan = ExactSum()
    for v in (1.0, math.inf, 2.0):
        nan.add(v)
    assert nan.mean() == math.inf
    nan.add(-math.inf)
    assert math.isnan(ExactSum.from_state(json.loads(json.dumps(nan.state()))).mean())
    assert math.isnan(ExactSum().mean())
