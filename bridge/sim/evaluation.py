"""What a comparison of policies measures beyond :mod:`bridge.model.metrics`: near misses, trips
against free flow, path lengths and deadlock. The same definitions for every policy.

Definitions (fixed before any comparison was run):

- **near miss**: two bodies whose covering discs (radius: half the car's diagonal, 147.6
  for 260 x 140) would touch within :data:`TTC_THRESHOLD` = 50 steps at their current
  velocities (time-to-collision 0 < TTC < 50), while their rectangles do not overlap.
  Counted as events (a pair enters that state) and pair-steps; pairs with a learner (a
  driven body) only, as for collisions.
- **free-flow time** of a trip: (straight distance from where the destination was set to
  it, less the arrival radius) / the learned car's free cruising speed
  (:data:`bridge.policies.base.CRUISE` v_max). **trip-time ratio**: steps taken / free-flow
  time,
  per completed trip. **path-length ratio**: length driven / the same straight distance.
  A trip whose destination was drawn within the arrival radius has neither (no free-flow
  time: its ratio would be unbounded).
- **deadlock**: a driven body whose distance to its current destination has not fallen
  below its best so far minus :data:`PROGRESS_SHARE` (a tenth of the car length, 26) for
  :data:`DEADLOCK_STEPS` = 500 consecutive steps (at cruising speed a free car covers 282
  in that time). One event per body and destination; ``deadlocked_at_end`` counts bodies
  in that state when the run ends.
- **all arrived**: the first step at which every body seen has arrived at least once, and
  its ratio to the longest first-trip free-flow time (the circle benchmark's measure).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from bridge.model.contacts import rectangles_overlap
from bridge.model.metrics import ExactSum

TTC_THRESHOLD = 50.0  # steps
DEADLOCK_STEPS = 500
PROGRESS_SHARE = 0.1  # of the car length: PROGRESS = 26 for the paper's car


def time_to_contact(dr: np.ndarray, dv: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """When two discs at relative position ``dr`` and velocity ``dv`` ``[q, 2]`` first come
    within ``reach`` ``[q]`` (sum of radii): ``[q]``, 0 if already within, inf if never.
    """
    a = (dv * dv).sum(1)
    b = 2.0 * (dr * dv).sum(1)
    c = (dr * dr).sum(1) - reach * reach
    disc = b * b - 4.0 * a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (-b - np.sqrt(np.maximum(disc, 0.0))) / (2.0 * a)
    t = np.where((disc < 0) | (a == 0) | (t < 0), np.inf, t)
    return np.where(c <= 0, 0.0, t)


@dataclass(eq=False)
class Evaluation:
    """Online accumulator of the comparison metrics (checkpointable).

    Args:
        eps: time step; cruise: free cruising speed; arrival_radius, car_length: model
            units.
    """

    eps: float
    cruise: float
    arrival_radius: float
    car_length: float
    near_events: int = 0
    near_pair_steps: int = 0
    body_steps: int = 0
    # exact running sums, not lists: the state stays O(1) in the run's length
    trip_ratios: ExactSum = field(default_factory=ExactSum)
    path_ratios: ExactSum = field(default_factory=ExactSum)
    deadlock_events: int = 0
    deadlocked_ids: set = field(default_factory=set)
    arrived_ids: set = field(default_factory=set)
    seen_ids: set = field(default_factory=set)
    first_free_flow: float = 0.0
    all_arrived_step: int | None = None
    trips: dict = field(default_factory=dict)  # id -> [dest_step, d0, path, best, since, stuck]
    by_kind: dict = field(default_factory=dict)  # "a|b" -> [events, pair_steps]
    _near: set = field(default_factory=set)
    _overlap: set = field(default_factory=set)
    _present: set = field(default_factory=set)

    @property
    def progress(self) -> float:
        return PROGRESS_SHARE * self.car_length

    def update(self, step: int, ids, dest_step, r, r_next, dest, arrived, bodies) -> None:
        """One step of the driven bodies and what they sensed.

        Args:
            step: index; ids: ``[n]``; dest_step: ``[n]`` when each destination was set.
            r, r_next, dest: ``[n, 2]`` (dest: the one used this step); arrived: ``[n]``.
            bodies: every body at the start of the step, driven ones first:
                ``(ids [p], r [p, 2], v [p, 2], heading [p, 2], length [p], width [p],
                driven [p] bool)``.
        """
        ids = [str(i) for i in np.asarray(ids).tolist()]
        self.body_steps += len(ids)
        d_next = np.hypot(*(dest - r_next).T)
        moved = np.hypot(*(r_next - r).T)
        for j, i in enumerate(ids):
            t = self.trips.get(i)
            if t is None or t[0] != int(dest_step[j]):
                if i not in self.seen_ids:
                    self.seen_ids.add(i)
                    self.all_arrived_step = None
                d0 = float(np.hypot(*(dest[j] - r[j])))
                if t is None:
                    free = max(d0 - self.arrival_radius, 0.0) / self.cruise
                    self.first_free_flow = max(self.first_free_flow, free)
                t = self.trips[i] = [int(dest_step[j]), d0, 0.0, d0, step, False]
            t[2] += float(moved[j])
            if d_next[j] < t[3] - self.progress:
                t[3], t[4], t[5] = float(d_next[j]), step + 1, False
            elif not t[5] and step + 1 - t[4] >= DEADLOCK_STEPS and not arrived[j]:
                t[5] = True
                self.deadlock_events += 1
                self.deadlocked_ids.add(i)
            if arrived[j]:
                straight = t[1] - self.arrival_radius
                if straight > 0.0:  # a destination drawn within reach has no free-flow time
                    taken = step + 1 - t[0]
                    self.trip_ratios.add(taken * self.eps / (straight / self.cruise))
                    self.path_ratios.add(t[2] / straight)
                self.arrived_ids.add(i)
                t[0] = -1  # the next step starts a new trip
        if self.all_arrived_step is None and self.seen_ids and self.arrived_ids >= self.seen_ids:
            self.all_arrived_step = step + 1
        self._present = set(ids)
        self._near_misses(bodies)

    def _near_misses(self, bodies) -> None:
        all_ids, all_r, all_v, all_h, all_l, all_w, driven = bodies
        p = len(all_r)
        near: set = set()
        if p >= 2:
            radius = 0.5 * np.hypot(all_l, all_w)
            speed = np.hypot(all_v[:, 0], all_v[:, 1])
            reach = 2.0 * radius.max() + 2.0 * speed.max() * TTC_THRESHOLD * self.eps
            from scipy.spatial import cKDTree  # (0.3 s to import: only when used)

            pairs = cKDTree(all_r).query_pairs(reach, output_type="ndarray")
            if len(pairs):
                pairs = pairs[driven[pairs[:, 0]] | driven[pairs[:, 1]]]
                i, j = pairs[:, 0], pairs[:, 1]
                ttc = time_to_contact(
                    all_r[j] - all_r[i], all_v[j] - all_v[i], radius[i] + radius[j]
                )
                close = ttc < TTC_THRESHOLD * self.eps
                if close.any():
                    i, j = i[close], j[close]
                    hit = rectangles_overlap(
                        all_r[i],
                        all_h[i],
                        all_l[i],
                        all_w[i],
                        all_r[j],
                        all_h[j],
                        all_l[j],
                        all_w[j],
                    )
                    for a, b in zip(i[~hit].tolist(), j[~hit].tolist(), strict=True):
                        near.add(tuple(sorted((str(all_ids[a]), str(all_ids[b])))))
        self.near_events += len(near - self._near)
        self.near_pair_steps += len(near)
        self._near = near

    def count_kinds(self, ids, kinds, pairs) -> None:
        """Collisions per pair of kinds (a policy's name, or ``sensed``): events and
        pair-steps of this step's overlapping ``pairs`` ``[q, 2]`` into ``ids``/``kinds``."""
        now = set()
        for a, b in np.asarray(pairs).reshape(-1, 2).tolist():
            ka, kb = sorted((str(kinds[a]), str(kinds[b])))
            key = (*sorted((str(ids[a]), str(ids[b]))), f"{ka}|{kb}")
            now.add(key)
            self.by_kind.setdefault(key[2], [0, 0])[1] += 1
        for key in now - self._overlap:
            self.by_kind[key[2]][0] += 1
        self._overlap = now

    def deadlocked_at_end(self) -> int:
        return sum(1 for i, t in self.trips.items() if t[5] and t[0] != -1 and i in self._present)

    def summary(self) -> dict:
        ratio = math.nan
        if self.all_arrived_step is not None and self.first_free_flow > 0:
            ratio = self.all_arrived_step * self.eps / self.first_free_flow
        return {
            "near_miss_events": self.near_events,
            "near_miss_pair_steps": self.near_pair_steps,
            "near_miss_pair_steps_per_1000": (
                1000.0 * self.near_pair_steps / self.body_steps if self.body_steps else math.nan
            ),
            "trip_time_ratio": self.trip_ratios.mean(),
            "path_length_ratio": self.path_ratios.mean(),
            "deadlock_events": self.deadlock_events,
            "deadlocked_bodies": len(self.deadlocked_ids),
            "deadlocked_at_end": self.deadlocked_at_end(),
            "all_arrived_step": self.all_arrived_step,
            "all_arrived_ratio": ratio,
            "first_free_flow_steps": self.first_free_flow / self.eps,
            **{f"collision_events[{k}]": v[0] for k, v in sorted(self.by_kind.items())},
            **{f"overlap_pair_steps[{k}]": v[1] for k, v in sorted(self.by_kind.items())},
        }

    def state(self) -> dict:
        return {
            "near_events": self.near_events,
            "near_pair_steps": self.near_pair_steps,
            "body_steps": self.body_steps,
            "trip_ratios": self.trip_ratios.state(),
            "path_ratios": self.path_ratios.state(),
            "deadlock_events": self.deadlock_events,
            "deadlocked_ids": sorted(self.deadlocked_ids),
            "arrived_ids": sorted(self.arrived_ids),
            "seen_ids": sorted(self.seen_ids),
            "first_free_flow": self.first_free_flow,
            "all_arrived_step": self.all_arrived_step,
            "trips": self.trips,
            "near": sorted(list(p) for p in self._near),
            "present": sorted(self._present),
            "by_kind": self.by_kind,
            "overlap": sorted(list(p) for p in self._overlap),
        }

    def restore(self, d: dict) -> None:
        self.near_events, self.near_pair_steps = d["near_events"], d["near_pair_steps"]
        self.body_steps = d["body_steps"]
        self.trip_ratios, self.path_ratios = (_exact(d[k]) for k in ("trip_ratios", "path_ratios"))
        self.deadlock_events = d["deadlock_events"]
        self.deadlocked_ids = set(d["deadlocked_ids"])
        self.arrived_ids, self.seen_ids = set(d["arrived_ids"]), set(d["seen_ids"])
        self.first_free_flow, self.all_arrived_step = d["first_free_flow"], d["all_arrived_step"]
        self.trips = {k: list(v) for k, v in d["trips"].items()}
        self._near = {tuple(p) for p in d["near"]}
        self._present = set(d["present"])
        self.by_kind = {k: list(v) for k, v in d["by_kind"].items()}
        self._overlap = {tuple(p) for p in d["overlap"]}


def _exact(d) -> ExactSum:
    """An exact sum from a checkpoint (a list of terms: one written before the sums)."""
    if isinstance(d, dict):
        return ExactSum.from_state(d)
    acc = ExactSum()
    for x in d:
        acc.add(math.nan if x is None else x)
    return acc
