"""What a run measures (MODEL.md), shared by both backends and by the analysis.

Collisions use oriented rectangles (length along the heading) and the separating-axis
test; a pair that only touches does not overlap. Everything is vectorised per time step.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np

from bridge.core import jit as aot
from bridge.core.jit import njit
from bridge.model.neighbours import cell_lists

TAU_WINDOW = 1000
SMALL = 64  # up to this many cars, contacts test every pair directly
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
def _contacts(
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
    reach = aot.pick("max_diagonal", _max_diagonal)(lengths, widths)
    p = len(centres)
    if p <= SMALL:  # every pair is a candidate: cheaper than building a cell list
        offsets = neighbours = _NO_LIST
    else:
        offsets, neighbours = cell_lists(centres, p, reach)
    pairs, dmin = aot.pick("contacts", _contacts)(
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
def _min_distance_brute(c):
    best = np.inf
    for i in range(c.shape[0]):
        for j in range(i + 1, c.shape[0]):
            best = min(best, (c[i, 0] - c[j, 0]) ** 2 + (c[i, 1] - c[j, 1]) ** 2)
    return math.sqrt(best)


def min_centre_distance(centres: np.ndarray) -> float:
    """Smallest distance between any two centres ``[p, 2]`` (inf for p < 2)."""
    if len(centres) < 2:
        return math.inf
    if len(centres) <= 256:  # a k-d tree costs more than all pairs below this
        return float(_min_distance_brute(np.ascontiguousarray(centres, dtype=np.float64)))
    from scipy.spatial import cKDTree  # (0.3 s to import: only when used)

    d, _ = cKDTree(centres).query(centres, k=2)
    return float(d[:, 1].min())


# (the caller's output arrays: an array the build's export returns costs ~3 us to box)
@njit(cache=True)
def _arrived(r, dest, radius, out):
    count = 0
    for k in range(r.shape[0]):
        out[k] = math.hypot(r[k, 0] - dest[k, 0], r[k, 1] - dest[k, 1]) <= radius
        count += out[k]
    return count


def arrived(r: np.ndarray, dest: np.ndarray, radius: float) -> tuple[np.ndarray, int]:
    """Arrivals of a move (MODEL.md): the centre ends within ``radius`` of R.

    Args:
        r: ``[n, 2]`` centres after the move; dest: ``[n, 2]`` the destinations used.

    Returns:
        ``([n] bool, how many)``.
    """
    out = np.empty(len(r), bool)
    return out, aot.pick("arrived", _arrived, (r, dest), (2, 2))(r, dest, float(radius), out)


@njit(cache=True)
def _column_means(a, out):
    for k in range(a.shape[1]):
        out[k] = 0.0
    for i in range(a.shape[0]):
        for k in range(a.shape[1]):
            out[k] += a[i, k]
    for k in range(a.shape[1]):
        out[k] /= a.shape[0]


def exponential(t, a, tau, c):
    return a * np.exp(-t / tau) + c


# When the exponential describes the decay: its time constant is resolved inside the
# window (e^-3 = 5 % of A left at its end) and it explains half the variance or more of
# the first 5 tau (the paper's setting, seeds 0-4: 0.88-0.90; the stabilised one 0.89).
# Else "no fit": a tau of 10^7 steps is a straight line, not a decay time.
TAU_MAX_SHARE = 1 / 3
TAU_MIN_R2 = 0.5


@dataclass(frozen=True)
class DecayFit:
    """H(t) = A exp(-t/tau) + C fitted over the first steps, with its quality.

    Attributes:
        a, tau, c: the fit (tau in steps); NaN where the fit failed.
        r2: coefficient of determination of the fit over its first 5 tau (>= 10 steps;
            NaN: no fit made).
        ok: the exponential describes the decay (see :data:`TAU_MAX_SHARE`, ``TAU_MIN_R2``).
        reason: why not, when not ok ("" when ok).
    """

    a: float
    tau: float
    c: float
    r2: float
    ok: bool
    reason: str = ""


def fit_decay(mean_loss: np.ndarray, window: int = TAU_WINDOW) -> DecayFit:
    """Fit H(t) = A exp(-t/tau) + C over the first ``window`` steps and judge it.

    Args:
        mean_loss: ``[T]`` mean loss per step (steps 0, 1, ...).
    """
    nan = math.nan
    y = np.asarray(mean_loss[:window], dtype=np.float64)
    if len(y) < 10 or not np.all(np.isfinite(y)):
        return DecayFit(nan, nan, nan, nan, False, "too few finite steps")
    t = np.arange(len(y), dtype=np.float64)
    c0 = float(np.mean(y[-max(1, len(y) // 10) :]))
    from scipy.optimize import curve_fit  # 0.35 s to import: only when fitting

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # an unestimable covariance is fine here
            (a, tau, c), _ = curve_fit(exponential, t, y, p0=(y[0] - c0, 100.0, c0), maxfev=20000)
    except (RuntimeError, ValueError):
        return DecayFit(nan, nan, nan, nan, False, "the fit did not converge")
    a, tau, c = float(a), float(tau), float(c)
    # R^2 over the decay itself (5 tau, >= 10 steps): over the whole window a fast decay
    # is a few points among the plateau's fluctuations, which no smooth curve explains
    n = int(min(len(y), max(10, 5 * tau))) if tau > 0 else len(y)
    part = y[:n]
    total = float(np.sum((part - part.mean()) ** 2))
    with np.errstate(all="ignore"):
        resid = float(np.sum((part - exponential(t[:n], a, tau, c)) ** 2))
    r2 = 1.0 - resid / total if total > 0 else nan
    if not tau > 0:
        return DecayFit(a, tau, c, r2, False, f"tau = {tau:.3g} is not a decay")
    if tau > TAU_MAX_SHARE * len(y):
        return DecayFit(
            a, tau, c, r2, False, f"tau = {tau:.3g} steps is not resolved within {len(y)} steps"
        )
    if not r2 >= TAU_MIN_R2:
        return DecayFit(a, tau, c, r2, False, f"R^2 = {r2:.2f} < {TAU_MIN_R2}")
    return DecayFit(a, tau, c, r2, True)


def fit_tau(mean_loss: np.ndarray, window: int = TAU_WINDOW) -> float:
    """Decay time of H(t) = A exp(-t/tau) + C fitted over the first ``window`` steps.

    Args:
        mean_loss: ``[T]`` mean loss per step (steps 0, 1, ...).

    Returns:
        tau in steps, or NaN where the series is too short, the fit fails or does not
        describe the decay (:func:`fit_decay`).
    """
    f = fit_decay(mean_loss, window)
    return f.tau if f.ok else math.nan


@njit(cache=True)
def _tally(pairs, before, learner):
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
        while k < before.shape[0] and (
            before[k, 0] < i or (before[k, 0] == i and before[k, 1] < j)
        ):
            k += 1
        fresh = not (k < before.shape[0] and before[k, 0] == i and before[k, 1] == j)
        if learner[i] and learner[j]:
            both += 1
            new_both += fresh
        else:
            sensed += 1
            new_sensed += fresh
    return new_both, new_sensed, both, sensed


def _sorted_pairs(pairs: np.ndarray) -> np.ndarray:
    pairs = np.sort(pairs.reshape(-1, 2), axis=1)
    return np.ascontiguousarray(pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))], dtype=np.int64)


# Sensed bodies whose id starts with this are persons (the SUMO backend names them so:
# vehicle and person ids may coincide); every other sensed body is a vehicle.
PERSON_PREFIX = "person:"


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
    def overlapping(self) -> set[tuple[str, str]]:
        """The id pairs (sorted within the pair) overlapping at the last step."""
        return self._id_pairs()

    def _id_pairs(self, learner: np.ndarray | None = None) -> set[tuple[str, str]]:
        """The last step's overlapping pairs as sorted id pairs (learner-learner pairs only
        when ``learner`` ``[p]`` bool is given)."""
        ids = self._ids
        return {
            tuple(sorted((str(ids[i]), str(ids[j]))))
            for i, j in self._pairs.tolist()
            if learner is None or (learner[i] and learner[j])
        }

    def _before(self, ids: np.ndarray) -> np.ndarray:
        """The last step's pairs as sorted index pairs into ``ids`` (pairs with a body
        that is gone are dropped: they cannot go on overlapping)."""
        old = self._ids
        if ids is old or (len(ids) == len(old) and bool((ids == old).all())):
            return self._pairs
        index = {str(i): k for k, i in enumerate(ids.tolist())}
        kept = [(index[a], index[b]) for a, b in self.overlapping if a in index and b in index]
        return _sorted_pairs(np.array(kept, dtype=np.int64))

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
        before = self._before(ids)
        tally = aot.pick("tally", _tally)  # (pairs: contacts'; before: _sorted_pairs')
        new_both, new_sensed, both, sensed = tally(pairs, before, np.ascontiguousarray(learner))
        if sensed:  # few pairs: which of them involve a person
            old = set(map(tuple, before.tolist()))
            for i, j in pairs.tolist():
                if learner[i] and learner[j]:
                    continue
                if str(ids[j if learner[i] else i]).startswith(PERSON_PREFIX):
                    self.person_pair_steps += 1
                    self.person_events += (i, j) not in old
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


class ExactSum:
    """A sum of floats kept exactly (Shewchuk's partials, as :func:`math.fsum`), so that
    a mean over a run of any length is the correctly rounded one, in O(1) memory (a few
    partials) and the same after a resume.

    Non-finite terms are summed apart (``special``), so a NaN or an infinity comes out as
    it would from a plain sum.
    """

    __slots__ = ("partials", "special", "count")

    def __init__(self, partials=(), special: float = 0.0, count: int = 0) -> None:
        self.partials = [float(x) for x in partials]
        self.special, self.count = float(special), int(count)

    def add(self, x: float) -> None:
        x = float(x)
        self.count += 1
        if not math.isfinite(x):
            self.special += x
            return
        i, partials = 0, self.partials
        for y in partials:
            if abs(x) < abs(y):
                x, y = y, x
            hi = x + y
            lo = y - (hi - x)
            if lo:
                partials[i] = lo
                i += 1
            x = hi
        partials[i:] = [x]

    @property
    def total(self) -> float:
        return self.special if self.special != 0.0 else math.fsum(self.partials)

    def mean(self) -> float:
        """The correctly rounded mean (NaN when empty)."""
        if not self.count:
            return math.nan
        if self.special != 0.0:
            return self.special
        return math.fsum(self.partials) / self.count

    def state(self) -> dict:
        # the special sum as text: JSON has no NaN or infinity, and its sign matters
        return {"partials": list(self.partials), "special": repr(self.special), "count": self.count}

    @staticmethod
    def from_state(d: dict) -> ExactSum:
        return ExactSum(d["partials"], float(d["special"]), d["count"])

    def __eq__(self, other) -> bool:
        return isinstance(other, ExactSum) and repr(self.state()) == repr(other.state())

    def __repr__(self) -> str:
        return f"ExactSum({self.total!r}, count={self.count})"


def _row(x) -> list[float]:
    """A mean-loss row from JSON (null: NaN)."""
    return [math.nan if v is None else float(v) for v in x]


@dataclass
class RunMetrics:
    """Everything the summary reports, accumulated step by step (checkpointable).

    The state is O(1) in the run's length: the first :data:`TAU_WINDOW` rows of the mean
    loss (the tau fit's window), the last row, an exact running sum of H after the window
    (the plateau) and of the trip times. The whole per-step history goes to ``loss.parquet``
    (:class:`bridge.sim.recording.LossWriter`).

    Attributes:
        steps: steps recorded.
        head: ``[<= TAU_WINDOW]`` H of the first steps (the tau fit's window, and the
            first step's loss), averaged over the learning particles.
        last: the latest row (H, phi0, phi1, phi2) (None before the first step).
        plateau: H summed over the steps from :data:`TAU_WINDOW` on.
        particle_steps: learning-particle steps simulated.
        arrivals: arrivals counted; trip_steps: their trip times (steps from destination
            draw to arrival) summed; last_trips: the trip times of the latest step.
        arrived_ids: ids that arrived at least once; seen_ids: every learning id.
    """

    steps: int = 0
    head: list = field(default_factory=list)
    last: list | None = None
    plateau: ExactSum = field(default_factory=ExactSum)
    particle_steps: int = 0
    arrivals: int = 0
    trip_steps: int = 0
    arrived_ids: set = field(default_factory=set)
    seen_ids: set = field(default_factory=set)
    collisions: CollisionCounter = field(default_factory=CollisionCounter)
    last_trips: list = field(default_factory=list, compare=False)
    _last_ids: object = field(default=None, repr=False, compare=False)

    def record_loss(self, row) -> None:
        """One step's mean-loss row (H, phi0, phi1, phi2)."""
        row = [float(x) for x in row]
        if self.steps < TAU_WINDOW:
            self.head.append(row[0])
        else:
            self.plateau.add(row[0])
        self.last = row
        self.steps += 1

    @staticmethod
    def from_mean_loss(rows) -> RunMetrics:
        """Metrics of a mean-loss history ``[T, 4]`` alone (no particles, no arrivals)."""
        m = RunMetrics()
        for row in rows:
            m.record_loss(row)
        return m

    def record_step(
        self, ids, loss: np.ndarray, arrived: np.ndarray, trips, scored: np.ndarray | None = None
    ) -> None:
        """Loss ``[n, 4]``, arrived ``[n]`` bool, trips ``[n]`` (trip time where arrived;
        may be None when nobody arrived); scored: ``[n]`` bool, the rows whose loss enters
        the mean (default all; a policy without a loss has NaN rows)."""
        # (the loop checks the step is finite before it records it)
        if scored is not None:
            loss = loss[scored]
        if len(loss):
            means = np.empty(loss.shape[1])
            aot.pick("column_means", _column_means, (loss,), (2,))(loss, means)
            self.record_loss(means.tolist())
        else:
            self.record_loss([math.nan] * 4)
        self.particle_steps += len(ids)
        if ids is not self._last_ids:  # the same id array while the set is unchanged
            self.seen_ids.update(map(str, ids.tolist() if isinstance(ids, np.ndarray) else ids))
            self._last_ids = ids
        self.last_trips = []
        if trips is not None and arrived.any():
            self.arrivals += int(arrived.sum())
            self.last_trips = [int(t) for t in trips[arrived]]
            self.trip_steps += sum(self.last_trips)
            self.arrived_ids.update(str(i) for i in np.asarray(ids)[arrived])

    def summary(self) -> dict:
        head = np.asarray(self.head, dtype=np.float64)
        per_k = 1000.0 / self.particle_steps if self.particle_steps else math.nan
        c = self.collisions
        return {
            "steps": self.steps,
            "particle_steps": self.particle_steps,
            **_tau_entries(fit_decay(head)),
            "loss_initial": float(head[0]) if len(head) else math.nan,
            "loss_plateau": self.plateau.mean(),
            "loss_final": self.last[0] if self.last is not None else math.nan,
            "arrivals": self.arrivals,
            "share_arrived": len(self.arrived_ids) / len(self.seen_ids) if self.seen_ids else 0.0,
            # an exact integer sum over a count: the correctly rounded mean
            "mean_trip_time": self.trip_steps / self.arrivals if self.arrivals else math.nan,
            "collision_events": c.events,
            "collision_events_per_1000": c.events * per_k,
            "overlap_pair_steps": c.pair_steps,
            "overlap_pair_steps_per_1000": c.pair_steps * per_k,
            "spawn_overlaps": c.spawn_events,
            "collision_events_after_spawn": c.events - c.spawn_events,
            "collision_events_after_spawn_per_1000": (c.events - c.spawn_events) * per_k,
            "overlap_pair_steps_after_spawn": c.pair_steps - c.spawn_pair_steps,
            "sensed_collision_events": c.sensed_events,
            "sensed_overlap_pair_steps": c.sensed_pair_steps,
            "vehicle_collision_events": c.sensed_events - c.person_events,
            "vehicle_overlap_pair_steps": c.sensed_pair_steps - c.person_pair_steps,
            "person_collision_events": c.person_events,
            "person_overlap_pair_steps": c.person_pair_steps,
            "min_centre_distance": c.min_distance,
        }

    def state(self) -> dict:
        return {
            "steps": self.steps,
            "head": self.head,
            "last": self.last,
            "plateau": self.plateau.state(),
            "particle_steps": self.particle_steps,
            "arrivals": self.arrivals,
            "trip_steps": self.trip_steps,
            "arrived_ids": sorted(self.arrived_ids),
            "seen_ids": sorted(self.seen_ids),
            "collisions": self.collisions.state(),
        }

    @staticmethod
    def from_state(d: dict) -> RunMetrics:
        common = {
            "particle_steps": d["particle_steps"],
            "arrivals": d["arrivals"],
            "arrived_ids": set(d["arrived_ids"]),
            "seen_ids": set(d["seen_ids"]),
            "collisions": CollisionCounter.from_state(d["collisions"]),
        }
        if "mean_loss" in d:  # a checkpoint before loss.parquet: the whole history
            m = RunMetrics.from_mean_loss(_row(x) for x in d["mean_loss"])
            m.trip_steps = sum(int(t) for t in d["trip_times"])
            for k, v in common.items():
                setattr(m, k, v)
            return m
        last = d["last"]
        return RunMetrics(
            steps=d["steps"],
            head=_row(d["head"]),
            last=None if last is None else _row(last),
            plateau=ExactSum.from_state(d["plateau"]),
            trip_steps=d["trip_steps"],
            **common,
        )


def _tau_entries(f: DecayFit) -> dict:
    """The summary's tau (NaN when there is no fit), its R^2 and, when not ok, why."""
    return {
        "tau": f.tau if f.ok else math.nan,
        "tau_r2": f.r2,
        "tau_fit": "ok" if f.ok else f"no fit: {f.reason}",
    }
