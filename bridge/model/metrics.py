"""What a run measures (bridge/model/MODEL.md), shared by both backends and the analysis:
the mean loss and its decay fit, arrivals, collisions (counted by
:class:`bridge.model.contacts.CollisionCounter`), the closest approach.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np

from bridge.core import jit as aot
from bridge.core import libm
from bridge.core.jit import njit
from bridge.model.contacts import CollisionCounter

TAU_WINDOW = 1000


@njit(cache=True)
def arrived_into(r, dest, radius, out):
    """:func:`arrived`'s test written into ``out [n]`` (bool); returns how many arrived
    (compiled, the caller's buffer: the burst's and the build's export)."""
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
    return out, aot.pick("arrived", arrived_into, (r, dest), (2, 2))(r, dest, float(radius), out)


@njit(cache=True)
def column_means_into(a, out):
    """The mean of each column of ``a [m, k]`` written into ``out [k]`` (compiled; the
    mean-loss row of a step)."""
    for k in range(a.shape[1]):
        out[k] = 0.0
    for i in range(a.shape[0]):
        for k in range(a.shape[1]):
            out[k] += a[i, k]
    for k in range(a.shape[1]):
        out[k] /= a.shape[0]


def exponential(t, a, tau, c):
    return a * libm.exp(-t / tau) + c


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
            aot.pick("column_means", column_means_into, (loss,), (2,))(loss, means)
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

    def record_rows(self, rows: np.ndarray, n: int) -> None:
        """Steps of the same ``n`` learners, none arriving, given as their mean-loss rows
        ``[k, 4]`` (a burst, :mod:`bridge.model.burst`): as ``record_step`` k times."""
        for row in rows.tolist():
            self.record_loss(row)
        self.particle_steps += n * len(rows)
        self.last_trips = []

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
