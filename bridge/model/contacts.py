"""Contacts of oriented rectangles: overlap tests, close pairs, and the collision tally.

A body is a rectangle of its length along its heading and its width across; two overlap
when the separating-axis test finds no axis that separates them (a pair that only touches
does not overlap). Everything is vectorised per time step; the close pairs come from cell
lists (:func:`bridge.model.neighbours.cell_lists`) beyond :data:`SMALL` bodies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from bridge.core import jit as aot
from bridge.core.jit import njit
from bridge.model.neighbours import cell_lists

SMALL = 64  # up to this many cars, contacts test every pair directly
BRUTE = 256  # up to this many centres, the closest pair by all pairs (beyond: a k-d tree)
_NO_LIST = np.zeros(1, np.int64)


@njit(cache=True)
def _overlap(cax, cay, hax, hay, la, wa, cbx, cby, hbx, hby, lb, wb):
    """Separating-axis test of two oriented rectangles (the one collision test).

    Axes: both cars' headings and their normals. Half-extents ``l/2`` along the heading,
    ``w/2`` across. Touching (projections meeting exactly) is not an overlap.
    """
    pax, pay, pbx, pby = -hay, hax, -hby, hbx
    dx, dy = cbx - cax, cby - cay
    for k in range(4):
        if k == 0:
            nx, ny = hax, hay
        elif k == 1:
            nx, ny = pax, pay
        elif k == 2:
            nx, ny = hbx, hby
        else:
            nx, ny = pbx, pby
        ra = 0.5 * la * abs(hax * nx + hay * ny) + 0.5 * wa * abs(pax * nx + pay * ny)
        rb = 0.5 * lb * abs(hbx * nx + hby * ny) + 0.5 * wb * abs(pbx * nx + pby * ny)
        if abs(dx * nx + dy * ny) >= ra + rb:
            return False
    return True


@njit(cache=True)
def _overlap_many(ca, ha, la, wa, cb, hb, lb, wb):
    out = np.empty(ca.shape[0], np.bool_)
    for q in range(ca.shape[0]):
        out[q] = _overlap(
            ca[q, 0],
            ca[q, 1],
            ha[q, 0],
            ha[q, 1],
            la[q],
            wa[q],
            cb[q, 0],
            cb[q, 1],
            hb[q, 0],
            hb[q, 1],
            lb[q],
            wb[q],
        )
    return out


def rectangles_overlap(
    ca: np.ndarray,
    ha: np.ndarray,
    la,
    wa,
    cb: np.ndarray,
    hb: np.ndarray,
    lb,
    wb,
) -> np.ndarray:
    """Separating-axis test of oriented rectangles, pairwise along the leading axis.

    Args:
        ca, cb: ``[q, 2]`` centres; ha, hb: ``[q, 2]`` unit headings (length axis).
        la, wa, lb, wb: lengths and widths, scalars or ``[q]``.

    Returns:
        ``[q]`` bool: the interiors intersect.
    """
    ca, ha, cb, hb = (
        np.ascontiguousarray(a, dtype=np.float64).reshape(-1, 2) for a in (ca, ha, cb, hb)
    )
    q = len(ca)
    la, wa, lb, wb = (
        np.broadcast_to(np.asarray(a, dtype=np.float64), (q,)).copy() for a in (la, wa, lb, wb)
    )
    return _overlap_many(ca, ha, la, wa, cb, hb, lb, wb)


@njit(cache=True)
def _max_diagonal(lengths, widths):
    reach = 0.0
    for k in range(lengths.shape[0]):
        reach = max(reach, math.hypot(lengths[k], widths[k]))
    return reach


@njit(cache=True)
def overlapping_pairs(
    centres, headings, lengths, widths, learner, offsets, neighbours, reach, every, with_learner
):
    """Overlapping pairs (i < j, sorted) and the smallest learner-learner distance below
    ``reach``; with ``with_learner`` only pairs with at least one learner.

    Candidates: the CSR lists, or with ``every`` all pairs (cheaper for a few cars).
    """
    count = 0
    res = np.empty((16, 2), np.int64)
    best = reach * reach
    reach2 = reach * reach
    p = centres.shape[0]
    for i in range(p):
        lo, hi = (i + 1, p) if every else (offsets[i], offsets[i + 1])
        for k in range(lo, hi):
            j = k if every else neighbours[k]
            if j <= i:
                continue
            d2 = (centres[i, 0] - centres[j, 0]) ** 2 + (centres[i, 1] - centres[j, 1]) ** 2
            if d2 >= reach2:
                continue  # farther than two half-diagonals: cannot overlap
            if with_learner and not (learner[i] or learner[j]):
                continue
            if learner[i] and learner[j]:
                best = min(best, d2)
            if _overlap(
                centres[i, 0],
                centres[i, 1],
                headings[i, 0],
                headings[i, 1],
                lengths[i],
                widths[i],
                centres[j, 0],
                centres[j, 1],
                headings[j, 0],
                headings[j, 1],
                lengths[j],
                widths[j],
            ):
                if count == res.shape[0]:
                    grown = np.empty((2 * count, 2), np.int64)
                    for c in range(count):  # (a loop: see kernels._settle_update)
                        grown[c, 0], grown[c, 1] = res[c, 0], res[c, 1]
                    res = grown
                res[count, 0], res[count, 1] = i, j
                count += 1
    return res[:count].copy(), math.sqrt(best)


def reach_of(lengths: np.ndarray, widths: np.ndarray) -> float:
    """The contacts' reach for bodies of these sizes ``[p]`` (float64, C-contiguous): the
    largest car diagonal, two half-diagonals (no pair farther apart can overlap)."""
    return aot.pick("max_diagonal", _max_diagonal)(lengths, widths)


def contacts(
    centres: np.ndarray,
    headings: np.ndarray,
    lengths: np.ndarray,
    widths: np.ndarray,
    learner: np.ndarray | None = None,
    with_learner: bool = False,
) -> tuple[np.ndarray, float, float]:
    """Overlapping pairs and the closest learner pair within reach, in one pass.

    Candidates come from a cell list of radius ``reach``, the largest car diagonal (two
    half-diagonals: no pair farther apart can overlap).

    Args:
        centres, headings: ``[p, 2]``; lengths, widths: ``[p]``; learner: ``[p]`` bool
            (default: all), which pairs count for the distance.
        with_learner: only pairs with at least one learner.

    Returns:
        ``(pairs [q, 2] i < j sorted, min learner distance (inf if none within reach),
        reach)``.
    """
    centres = np.ascontiguousarray(centres, dtype=np.float64).reshape(-1, 2)
    lengths, widths = (
        np.ascontiguousarray(a, dtype=np.float64).reshape(-1) for a in (lengths, widths)
    )
    if len(centres) < 2:
        return np.zeros((0, 2), dtype=np.int64), math.inf, 0.0
    headings = np.ascontiguousarray(headings, dtype=np.float64).reshape(-1, 2)
    learner = (
        np.ones(len(centres), bool) if learner is None else np.ascontiguousarray(learner, bool)
    )
    # (the arguments have the build's types: float64, int64, bool, contiguous)
    reach = reach_of(lengths, widths)
    p = len(centres)
    if p <= SMALL:  # every pair is a candidate: cheaper than building a cell list
        offsets = neighbours = _NO_LIST
    else:
        offsets, neighbours = cell_lists(centres, p, reach)
    pairs, dmin = aot.pick("contacts", overlapping_pairs)(
        centres,
        headings,
        lengths,
        widths,
        learner,
        offsets,
        neighbours,
        reach,
        p <= SMALL,
        bool(with_learner),
    )
    return pairs, float(dmin) if dmin < reach else math.inf, reach


@njit(cache=True)
def min_distance_brute(c):
    """Smallest distance between any two centres ``c [p, 2]`` (float64, C-contiguous), by
    all pairs (inf for p < 2): :func:`min_centre_distance` up to :data:`BRUTE` centres, and
    the fast lane's burst (:mod:`bridge.model.burst`)."""
    best = np.inf
    for i in range(c.shape[0]):
        for j in range(i + 1, c.shape[0]):
            best = min(best, (c[i, 0] - c[j, 0]) ** 2 + (c[i, 1] - c[j, 1]) ** 2)
    return math.sqrt(best)


def min_centre_distance(centres: np.ndarray) -> float:
    """Smallest distance between any two centres ``[p, 2]`` (inf for p < 2)."""
    if len(centres) < 2:
        return math.inf
    if len(centres) <= BRUTE:  # a k-d tree costs more than all pairs below this
        return float(min_distance_brute(np.ascontiguousarray(centres, dtype=np.float64)))
    from scipy.spatial import cKDTree  # (0.3 s to import: only when used)

    d, _ = cKDTree(centres).query(centres, k=2)
    return float(d[:, 1].min())


@njit(cache=True)
def _seen(before, k, i, j):
    """The walk through the last step's sorted pairs ``before`` ``[p, 2]`` that the
    tallies share: from row ``k``, past the pairs before ``(i, j)`` (this step's, taken in
    sorted order); ``(the row reached, whether (i, j) is there)``."""
    while k < before.shape[0] and (before[k, 0] < i or (before[k, 0] == i and before[k, 1] < j)):
        k += 1
    return k, k < before.shape[0] and before[k, 0] == i and before[k, 1] == j


# (the caller's output arrays: an array the build's export returns costs ~3 us to box)
@njit(cache=True)
def tally_pairs(pairs, before, learner):
    """Compare this step's overlapping pairs with the last step's, both ``[q, 2]`` sorted
    index pairs into the same bodies.

    Returns:
        (new learner-learner pairs, new learner-sensed pairs, learner-learner pairs,
        learner-sensed pairs).
    """
    new_both = new_sensed = both = sensed = 0
    k = 0
    for q in range(pairs.shape[0]):
        i, j = pairs[q, 0], pairs[q, 1]
        k, seen = _seen(before, k, i, j)
        fresh = not seen
        if learner[i] and learner[j]:
            both += 1
            new_both += fresh
        else:
            sensed += 1
            new_sensed += fresh
    return new_both, new_sensed, both, sensed


@njit(cache=True)
def tally_persons(pairs, before, learner, person):
    """Of this step's learner-sensed pairs (``pairs`` ``[q, 2]`` sorted index pairs, the
    last step's ``before`` the same), those with a person (``person`` ``[p]`` bool):
    ``(new ones, all)``."""
    events = steps = k = 0
    for q in range(pairs.shape[0]):
        i, j = pairs[q, 0], pairs[q, 1]
        k, seen = _seen(before, k, i, j)
        if (learner[i] and learner[j]) or not person[j if learner[i] else i]:
            continue
        steps += 1
        events += not seen
    return events, steps


def _sorted_pairs(pairs: np.ndarray) -> np.ndarray:
    pairs = np.sort(pairs.reshape(-1, 2), axis=1)
    return np.ascontiguousarray(pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))], dtype=np.int64)


def _index_pairs(id_pairs, ids: np.ndarray) -> np.ndarray:
    """Pairs of ids as sorted index pairs ``[q, 2]`` into ``ids`` (a pair with an id not
    among them dropped)."""
    if not id_pairs:
        return np.zeros((0, 2), np.int64)
    index = {str(i): k for k, i in enumerate(ids.tolist())}
    kept = [(index[a], index[b]) for a, b in id_pairs if a in index and b in index]
    return _sorted_pairs(np.array(kept, dtype=np.int64))


# Sensed bodies whose id starts with this are persons (the SUMO backend names them so:
# vehicle and person ids may coincide); every other sensed body is a vehicle.
PERSON_PREFIX = "person:"


def persons_of(ids) -> np.ndarray:
    """``[p]`` bool: which bodies ``ids`` are persons (:data:`PERSON_PREFIX`)."""
    return np.array([str(i).startswith(PERSON_PREFIX) for i in ids], dtype=bool)


@dataclass(eq=False)
class CollisionCounter:
    """Collision events (a pair starts to overlap) and overlap pair-steps, online.

    Pairs are keyed by the ids of the two cars; learner-learner and learner-sensed
    pairs are counted apart, and of the learner-sensed ones those with a person
    (:data:`PERSON_PREFIX`) once more. Sensed-sensed pairs are SUMO's business and not
    counted.
    The last step's pairs are kept as indices into its ids, so that a step with the
    same bodies compares integers only.

    Learner pairs that already overlap at the first counted step (MODEL.md's spawn keeps
    centres one car length apart, which lets two cars overlap at a corner, a start no
    policy can avoid) are counted apart as well: ``spawn_events`` of them, and
    ``spawn_pair_steps`` while that first overlap lasts.
    """

    events: int = 0
    pair_steps: int = 0
    sensed_events: int = 0
    sensed_pair_steps: int = 0
    person_events: int = 0
    person_pair_steps: int = 0
    min_distance: float = math.inf
    counted: bool = False
    spawn_events: int = 0
    spawn_pair_steps: int = 0
    spawn_live: set = field(default_factory=set)
    _ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=object), repr=False)
    _pairs: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int64), repr=False)

    @property
    def last_pairs(self) -> np.ndarray:
        """The last step's overlapping pairs ``[q, 2]``, indices into its bodies."""
        return self._pairs

    @property
    def last_ids(self) -> np.ndarray:
        """The ids of the last step's bodies (the array :meth:`update` was given)."""
        return self._ids

    def live_pairs(self, ids: np.ndarray) -> np.ndarray:
        """The spawn pairs still in their first overlap as sorted index pairs ``[q, 2]``
        into ``ids``."""
        return _index_pairs(self.spawn_live, ids)

    def absorb(self, tallies, ids, pairs: np.ndarray, live: np.ndarray, closest: float) -> None:
        """Steps counted elsewhere (:func:`bridge.model.burst.run`) of the same bodies
        ``ids`` (learners then sensed): ``tallies`` (events, pair-steps, spawn pair-steps,
        sensed events, sensed pair-steps, person events, person pair-steps) added, then the
        last step's overlapping pairs, the live spawn pairs (index pairs into ``ids``) and
        the closest approach."""
        counts = tallies.tolist()
        self.events += counts[0]
        self.pair_steps += counts[1]
        self.spawn_pair_steps += counts[2]
        self.sensed_events += counts[3]
        self.sensed_pair_steps += counts[4]
        self.person_events += counts[5]
        self.person_pair_steps += counts[6]
        self._ids, self._pairs = ids, pairs
        self.spawn_live = self._id_pairs(pairs=live)
        self.min_distance = float(closest)

    @property
    def overlapping(self) -> set[tuple[str, str]]:
        """The id pairs (sorted within the pair) overlapping at the last step."""
        return self._id_pairs()

    def _id_pairs(
        self, learner: np.ndarray | None = None, pairs: np.ndarray | None = None
    ) -> set[tuple[str, str]]:
        """The last step's overlapping pairs (or the index pairs ``pairs`` ``[q, 2]`` into
        its ids) as sorted id pairs; learner-learner pairs only when ``learner`` ``[p]``
        bool is given."""
        ids = self._ids
        return {
            tuple(sorted((str(ids[i]), str(ids[j]))))
            for i, j in (self._pairs if pairs is None else pairs).tolist()
            if learner is None or (learner[i] and learner[j])
        }

    def pairs_in(self, ids: np.ndarray) -> np.ndarray:
        """The last step's pairs as sorted index pairs into ``ids`` (pairs with a body
        that is gone are dropped: they cannot go on overlapping)."""
        old = self._ids
        if ids is old or (len(ids) == len(old) and bool((ids == old).all())):
            return self._pairs
        return _index_pairs(self.overlapping, ids)

    def update(
        self,
        ids: np.ndarray,
        learner: np.ndarray,
        centres: np.ndarray,
        headings: np.ndarray,
        lengths: np.ndarray,
        widths: np.ndarray,
    ) -> None:
        """Count one time step.

        Args:
            ids: ``[p]`` str; learner: ``[p]`` bool (False: a sensed body).
            centres, headings: ``[p, 2]``; lengths, widths: ``[p]``.
        """
        ids, learner = np.asarray(ids, dtype=object), np.asarray(learner, dtype=bool)
        pairs, dmin, reach = contacts(centres, headings, lengths, widths, learner, True)
        before = self.pairs_in(ids)
        tally = aot.pick("tally", tally_pairs)  # (pairs: contacts'; before: _sorted_pairs')
        learner = np.ascontiguousarray(learner)
        new_both, new_sensed, both, sensed = tally(pairs, before, learner)
        if sensed:  # (rare: which of them involve a person)
            persons = aot.pick("tally_persons", tally_persons)
            events, steps = persons(pairs, before, learner, persons_of(ids.tolist()))
            self.person_events += events
            self.person_pair_steps += steps
        self.events += new_both
        self.sensed_events += new_sensed
        self.pair_steps += both
        self.sensed_pair_steps += sensed
        self._ids, self._pairs = ids, pairs
        if not self.counted:
            self.counted, self.spawn_events = True, new_both
            self.spawn_live = self._id_pairs(learner)
        elif self.spawn_live:  # the spawn pairs still in their first overlap
            self.spawn_live &= self._id_pairs(learner)
        self.spawn_pair_steps += len(self.spawn_live)
        if dmin == math.inf and self.min_distance > reach and learner.sum() >= 2:
            dmin = min_centre_distance(centres[learner])  # nobody within reach: look further
        self.min_distance = min(self.min_distance, dmin)

    def state(self) -> dict:
        return {
            "overlapping": sorted([list(k) for k in self.overlapping]),
            "counted": self.counted,
            "spawn_events": self.spawn_events,
            "spawn_pair_steps": self.spawn_pair_steps,
            "spawn_live": sorted([list(k) for k in self.spawn_live]),
            "events": self.events,
            "pair_steps": self.pair_steps,
            "sensed_events": self.sensed_events,
            "sensed_pair_steps": self.sensed_pair_steps,
            "person_events": self.person_events,
            "person_pair_steps": self.person_pair_steps,
            "min_distance": self.min_distance,
        }

    def __eq__(self, other) -> bool:
        return isinstance(other, CollisionCounter) and self.state() == other.state()

    @staticmethod
    def from_state(d: dict) -> CollisionCounter:
        d = dict(d)
        keys = [tuple(k) for k in d.pop("overlapping")]
        # a checkpoint from before the spawn counts: counted, with no spawn overlap known
        d.setdefault("counted", True)
        d["spawn_live"] = {tuple(k) for k in d.get("spawn_live", [])}
        ids = np.array(sorted({i for k in keys for i in k}), dtype=object)
        index = {i: k for k, i in enumerate(ids.tolist())}
        pairs = _sorted_pairs(np.array([(index[a], index[b]) for a, b in keys], np.int64))
        return CollisionCounter(**d, _ids=ids, _pairs=pairs)
