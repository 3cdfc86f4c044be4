"""K model steps per host step: a :class:`~bridge.sim.backend.Backend` around another.

SUMO steps its traffic every ``step-length`` seconds; a learner at SUMO's speeds would
move far more than the paper's 1/260 of its length per step (bridge/model/MODEL.md: v_max
x eps = 1 unit against a 260-unit car). :class:`SubstepBackend` lets the model take K
steps per host step, the coupling none the wiser:

- at sub-step 0 it reports the host's own snapshot, unchanged (so K = 1 is the host);
- at sub-step k = 1..K-1 the learners are the model's state as last written (r, v,
  heading, never round-tripped through the host), the sensed bodies are where their
  velocity puts them, ``r + (k eps) v`` from the host step, and learners parked within
  this host step rest where they stopped;
- the model's write reaches the host once per host step, at sub-step K-1, and the host
  advances once every K model steps;
- a learner placed at sub-step k is the host's at once (SUMO moves it off the depot) and
  the model's from sub-step k+1, at rest; one leaving (``remove``) leaves the host at
  once; one parked (``park``) is written to the host where it stopped and parked there;
- learners the host takes away (SUMO's teleports) are the host's business: they show at
  the next host step, whose snapshot is the host's.

A checkpoint may fall between host steps (an interrupt, a divergence): :meth:`state`
holds the sub-step and the host's time, and :meth:`resume_at` restarts the host at that
time with the checkpoint's learners and goes on from the same sub-step.

:func:`auto_substeps` is the automatic choice of K; :class:`SubstepDepartures` replays a
scenario's departures in model steps for the standalone world.
"""

from __future__ import annotations

import dataclasses
import math
from decimal import Decimal

import numpy as np

from bridge.core.config import OutputConfig
from bridge.core.errors import ConfigError
from bridge.core.units import PAPER_CAR_LENGTH
from bridge.model.burst import Drift
from bridge.sim.backend import Bodies, Snapshot

AUTO = "auto"


def auto_substeps(max_speed: float, step_length: float, length: float) -> int:
    """The fewest model steps per host step that keep a learner at ``max_speed`` within
    the paper's regime, at most 1/``PAPER_CAR_LENGTH`` of its ``length`` per model step:
    ``ceil(max_speed x step_length x 260 / length)``, in decimal from the values as
    written (0.2 m/s x 0.1 s x 260 / 5.2 m is exactly 1, not 1 + 2e-16).

    Args:
        max_speed: m/s; step_length: s; length: the learner's car, m.
    """
    m, s, n, L = (
        Decimal(repr(float(a))) for a in (max_speed, step_length, PAPER_CAR_LENGTH, length)
    )
    return max(1, math.ceil(m * s * n / L))


#: the learners' car is warned of when it moves more than this fraction of its length per
#: model step: 10x the paper's 1/260 (its 260-unit car moves at most 1 unit per step).
#: Within a factor 10 the model's dynamics (step eps against the car's size and its passing
#: distance) stay close to those it was trained and measured in; beyond it a learner may
#: cross another's body in a few steps.
REGIME_STEP_FRACTION = 1.0 / 26.0


def regime_notes(lt, step_length: float, length: float, substeps: int = 1) -> list[str]:
    """A warning when the learners move more than :data:`REGIME_STEP_FRACTION` of their
    car's length per model step.

    Args:
        lt: the learning vType (:class:`bridge.sumo.learners.LearnerType`: ``max_speed``
            m/s, ``length`` m, ``id``, ``file``).
        step_length: SUMO's, s; length: the car in model units; substeps: model steps
            per SUMO step.
    """
    per_step = lt.max_speed * step_length / substeps / lt.length  # car lengths
    if per_step <= REGIME_STEP_FRACTION:
        return []
    auto = auto_substeps(lt.max_speed, step_length, lt.length)
    paper = PAPER_CAR_LENGTH
    return [
        f"the learners' car is {length:.3g} units long and moves up to {per_step:.3g} car "
        f"lengths per model step (one unit = maxSpeed x step-length / substeps = "
        f"{lt.max_speed:g} m/s x {step_length:g} s / {substeps}); the paper's car is "
        f"{paper:g} units long and moves 1/{paper:g} = {1 / paper:.2g} of its length per "
        "step, so the model runs far outside the regime it was built for: give the learning "
        f'vType <param key="bridge.substeps" value="auto"/> or --set substeps=auto ({auto} '
        "model steps per SUMO step), or lower the learning vType's maxSpeed or SUMO's "
        f"step-length (vType '{lt.id}' in {lt.file})"
    ]


def parse_substeps(value, origin: str) -> int | None:
    """``bridge.substeps``: an integer >= 1, or ``auto`` (returned as None)."""
    text = str(value).strip()
    if text.lower() == AUTO:
        return None
    try:
        k = int(text)
    except ValueError:
        k = 0
    if k < 1:
        raise ConfigError(f"{origin}: {text!r} must be an integer >= 1 or {AUTO}")
    return k


def parse_switch(value, origin: str) -> bool:
    """An on/off value (``on``, ``off``, ``true``, ``false``, ``1``, ``0``)."""
    text = str(value).strip().lower()
    if text in ("on", "true", "1", "yes"):
        return True
    if text in ("off", "false", "0", "no"):
        return False
    raise ConfigError(f"{origin}: {value!r} must be on or off")


def chosen_substeps(chosen: dict, max_speed: float, step_length: float, length: float):
    """``(K, chosen by auto, trace every model step)`` of a scenario's chosen values
    (``key -> (value, origin)``): ``bridge.substeps`` (default 1: a model step is a SUMO
    step, as before sub-steps existed) and ``bridge.trace_substeps`` (default off).

    Args:
        max_speed: the learners' maxSpeed, m/s; step_length: SUMO's, s; length: the
            learners' car, m (for ``auto``: :func:`auto_substeps`).
    """
    k = parse_substeps(*chosen.get("substeps", ("1", "")))
    auto = k is None
    if auto:
        k = auto_substeps(max_speed, step_length, length)
    return k, auto, parse_switch(*chosen.get("trace_substeps", ("off", "")))


def substep_output(output: OutputConfig, substeps: int, per_model: bool) -> OutputConfig:
    """The output settings in model steps: checkpoints every ``checkpoint_every`` SUMO
    steps, the trace every ``trace_every`` SUMO steps (``per_model``: model steps)."""
    if substeps == 1:
        return output
    every = output.trace_every if per_model else output.trace_every * substeps
    return dataclasses.replace(
        output, trace_every=every, checkpoint_every=output.checkpoint_every * substeps
    )


def resumed_sets(state: dict) -> list[str]:
    """The ``--set`` items that choose a checkpoint's K again (its backend state,
    :meth:`SubstepBackend.state`; none for a checkpoint from before sub-steps)."""
    if "substeps" not in state:
        return []
    k = AUTO if state.get("substeps_auto") else str(int(state["substeps"]))
    trace = "on" if state.get("trace_substeps") else "off"
    return [f"substeps={k}", f"trace_substeps={trace}"]


class SubstepBackend:
    """``substeps`` model steps per step of ``inner`` (see the module's docstring).

    Args:
        inner: the host (:class:`bridge.sumo.backend.SumoBackend`, or any backend).
        substeps: K >= 1.
        step_time: one host step in the host's time (SUMO: step-length, s).
        eps: one model step in model time (the sensed bodies move ``eps v`` per step).
        size_of: ``f(ids) -> (length [n], width [n])`` model units, of learners the model
            drives from the sub-step after their placement (before the host shows them).
        speed_mps: m/s per model speed unit, for :meth:`end_report`'s learner speeds.
        record: more for :meth:`state` to keep (how K was chosen: :func:`resumed_sets`).

    Other attributes (``type_of``, ``show_destinations``, ``new_losses``, ...) are the
    host's.
    """

    def __init__(self, inner, substeps: int, step_time: float, eps: float = 1.0, size_of=None,
                 speed_mps: float = 1.0, record: dict | None = None) -> None:  # fmt: skip
        if not (isinstance(substeps, int) and substeps >= 1):
            raise ConfigError(f"substeps must be an integer >= 1, got {substeps!r}")
        self.inner, self.substeps = inner, substeps
        self.step_time, self.eps, self.speed_mps = float(step_time), float(eps), speed_mps
        self.size_of, self.record = size_of, dict(record or {})
        self.substep = 0  # model steps taken since the host's last step
        self._base: Snapshot | None = None  # the host's snapshot of its last step
        self._snap: Snapshot | None = None  # the snapshot at a sub-step k > 0
        self._current = Bodies.empty()  # the learners of the last snapshot read
        self._next: list | None = None  # the learners after this model step (k < K-1)
        self._resting = Bodies.empty()  # learners parked within this host step
        self._pending: list[str] = []
        self._speeds = [0.0, 0, math.inf, -math.inf]  # sum, count, min, max (model units)
        self._collisions = None

    def __getattr__(self, name: str):
        inner = self.__dict__.get("inner")
        if inner is None or name.startswith("__"):
            raise AttributeError(name)
        return getattr(inner, name)

    @property
    def time(self) -> float:
        """The host's time, plus k host steps / K between its steps."""
        if self.substep == 0 or self._base is None:
            return self.inner.time
        return self._base.time + self.substep * self.step_time / self.substeps

    # -- the protocol ---------------------------------------------------------------

    def read(self) -> Snapshot:
        """The host's snapshot at sub-step 0; between host steps, the kept state."""
        if self.substep == 0:
            snap = self._base = self.inner.read()
            self._pending = list(snap.pending)
        else:
            snap = self._snap
        self._current = snap.learners
        return snap

    def write(self, ids, r, v, heading) -> None:
        """The model's motion: to the host at sub-step K-1, else kept for the next one."""
        self._record_speeds(v)
        if self.substep == self.substeps - 1:
            self._next = None
            self.inner.write(ids, r, v, heading)
            return
        cur = self._current
        if ids is cur.ids:
            length, width = cur.length, cur.width
        else:
            row = {i: k for k, i in enumerate(cur.ids.tolist())}
            k = np.array([row[i] for i in ids], dtype=np.int64)
            length, width = cur.length[k], cur.width[k]
        state = (np.array(a, dtype=np.float64).reshape(-1, 2) for a in (r, v, heading))
        self._next = [ids, *state, length, width]

    def place(self, ids, r, heading) -> None:
        """Into the host now; the model's from the next sub-step (at rest) unless the
        host's next step comes first."""
        ids = list(ids)
        self.inner.place(ids, r, heading)
        placed = set(ids)
        self._pending = [i for i in self._pending if i not in placed]
        if self._next is None or not ids:
            return
        length, width = self.size_of(ids)
        n = self._next
        self._next = [
            np.concatenate((np.asarray(n[0], dtype=object), np.array(ids, dtype=object))),
            np.concatenate((n[1], np.asarray(r, np.float64).reshape(-1, 2))),
            np.concatenate((n[2], np.zeros((len(ids), 2)))),
            np.concatenate((n[3], np.asarray(heading, np.float64).reshape(-1, 2))),
            np.concatenate((n[4], np.asarray(length, np.float64))),
            np.concatenate((n[5], np.asarray(width, np.float64))),
        ]

    def remove(self, ids) -> None:
        """Learners leave the host now (and the model's state)."""
        self.inner.remove(ids)
        gone = set(ids)
        self._pending = [i for i in self._pending if i not in gone]
        self._drop(gone)

    def park(self, ids) -> None:
        """Learners stop where this model step put them: written there to the host and
        parked by it; at rest among the sensed bodies until the host's next step."""
        if self._next is None:  # the host has this step's write
            self.inner.park(ids)
            return
        n, stop = self._next, set(ids)
        k = np.array([i in stop for i in np.asarray(n[0]).tolist()], dtype=bool)
        if not k.any():
            return
        sub = np.asarray(n[0], dtype=object)[k]
        self.inner.write(sub, n[1][k], n[2][k], n[3][k])
        self.inner.park(sub.tolist())
        rest = Bodies(sub, n[1][k], np.zeros((len(sub), 2)), n[3][k], n[4][k], n[5][k])
        self._resting = self._resting.then(rest)
        self._drop(stop)

    def commit(self) -> None:
        self.inner.commit()

    def advance(self) -> None:
        """One model step: the host's step every K of them."""
        self.substep += 1
        if self.substep == self.substeps:
            self.substep, self._next, self._snap = 0, None, None
            self._resting = Bodies.empty()
            self.inner.advance()
            return
        if self._next is not None:
            n = self._next
            ids = n[0] if isinstance(n[0], np.ndarray) else np.array(n[0], dtype=object)
            self._current = Bodies(ids, *n[1:])
            self._next = None
        self._snap = self._between(self._current)

    def close(self) -> None:
        self.inner.close()

    def quiet_steps(self, limit: int) -> int:
        """The fast lane's steps (:mod:`bridge.sim.lane`): those left in this host step, up
        to and including the one that writes to the host (K = 1: that one), where nobody
        is pending or parked within it and the host's step is quiet but for its sensed
        bodies (which :meth:`drift` moves), else 0."""
        quiet = getattr(self.inner, "quiet_steps", None)
        if quiet is None or self._pending or len(self._resting):
            return 0
        return min(limit, self.substeps - self.substep) if quiet(1, drifting=True) else 0

    def skip(self, steps: int) -> None:
        """:meth:`advance` over the steps :meth:`quiet_steps` allowed."""
        for _ in range(steps):
            self.advance()

    def drift(self) -> Drift:
        """How the sensed bodies move over the steps :meth:`quiet_steps` allowed: from
        where the host's step put them, at their velocity, ``eps`` per model step."""
        s = self._base.sensed
        r, v, h = (
            np.ascontiguousarray(a, np.float64).reshape(-1, 2) for a in (s.r, s.v, s.heading)
        )
        return Drift(r, v, h, self.substep, self.eps)

    def take(self, steps: int, ids, r, v, heading, velocities) -> None:
        """The fast lane's ``steps`` model steps from the current sub-step: the
        learners' state ``[n, 2]`` after them (to the host if the last is its sub-step
        K-1) and their velocity after each (``[steps, n, 2]``, for the speeds)."""
        if steps > 1:
            self._record_speeds(velocities[: steps - 1])
        self.substep += steps - 1
        self.write(ids, r, v, heading)
        self.advance()

    # -- pieces ---------------------------------------------------------------------

    def _between(self, learners: Bodies) -> Snapshot:
        """The snapshot at the current sub-step k > 0."""
        base, k = self._base, self.substep
        s = base.sensed
        if len(s):
            dt = k * self.eps
            s = Bodies(s.ids, s.r + dt * s.v, s.v.copy(), s.heading.copy(), s.length, s.width)
        time = base.time + k * self.step_time / self.substeps
        return Snapshot(time, learners, s.then(self._resting), tuple(self._pending))

    def _drop(self, gone: set) -> None:
        """Learners ``gone`` out of the state kept for the next sub-step."""
        n = self._next
        if n is None or not gone:
            return
        keep = np.array([i not in gone for i in np.asarray(n[0]).tolist()], dtype=bool)
        if not keep.all():
            self._next = [np.asarray(n[0], dtype=object)[keep], *(a[keep] for a in n[1:])]

    def _record_speeds(self, v) -> None:
        """The learners' speeds of one model step (``v`` ``[n, 2]``) or of several (``[k,
        n, 2]``): each step's sum (numpy's, of its row) added in turn."""
        v = np.asarray(v, dtype=np.float64)
        if not v.size:
            return
        speed = np.hypot(v[..., 0], v[..., 1]).reshape(-1, v.shape[-2])
        acc = self._speeds
        for total in speed.sum(axis=1).tolist():
            acc[0] += total
        acc[1] += speed.size
        acc[2] = min(acc[2], float(speed.min()))
        acc[3] = max(acc[3], float(speed.max()))

    # -- checkpoints and the summary ------------------------------------------------

    def state(self) -> dict:
        """The host's checkpoint state, the sub-step and the host's time."""
        inner = self.inner.state() if hasattr(self.inner, "state") else {}
        host_time = self.inner.time if self._base is None else self._base.time
        return {**inner, **self.record, "substeps": self.substeps, "substep": self.substep,
                "host_time": host_time}  # fmt: skip

    def resume_at(self, time, ids, r, v, heading, pending, *rest, substep: int = 0,
                  host_time: float | None = None) -> None:  # fmt: skip
        """The host's ``resume_at`` (SUMO: :meth:`bridge.sumo.backend.SumoBackend.resume_at`,
        ``rest`` its parked learners and losses); a checkpoint between host steps resumes
        the host at ``host_time`` with the checkpoint's learners and goes on from
        ``substep``, the learners the checkpoint's, the sensed bodies moved from the
        host's snapshot."""
        if not substep:
            self.inner.resume_at(time, ids, r, v, heading, pending, *rest)
            return
        if not 0 < substep < self.substeps or host_time is None:
            raise ConfigError(f"a checkpoint at sub-step {substep} of {self.substeps}")
        self.inner.resume_at(host_time, ids, r, v, heading, pending, *rest)
        self._base = self.inner.read()
        self.substep, self._pending = int(substep), [str(i) for i in pending]
        ids = [str(i) for i in ids]
        length, width = self.size_of(ids) if ids else (np.zeros(0), np.zeros(0))
        state = (np.array(a, dtype=np.float64).reshape(-1, 2) for a in (r, v, heading))
        self._current = Bodies(np.array(ids, dtype=object), *state, length, width)
        self._snap = self._between(self._current)

    def watch(self, collisions) -> None:
        """``collisions()``: the run's :class:`~bridge.model.contacts.CollisionCounter`,
        for :meth:`end_report`'s collisions by kind."""
        self._collisions = collisions

    def end_report(self) -> dict:
        """The host's end report, the learners' speeds (m/s, over every learner and
        model step written) and the collision events by kind."""
        out = self.inner.end_report() if hasattr(self.inner, "end_report") else {}
        total, n, lo, hi = self._speeds
        f = self.speed_mps
        out["learner_speed_mps"] = (
            {"mean": total / n * f, "min": lo * f, "max": hi * f, "learner_steps": n} if n else None
        )
        if self._collisions is not None:
            c = self._collisions()
            out["collision_events_by_kind"] = {
                "learner": c.events - c.sensed_events,
                "vehicle": c.sensed_events - c.person_events,
                "person": c.person_events,
            }
        return out


class SubstepDepartures:
    """A scenario's :class:`~bridge.sim.departures.Departures` in model steps, K per host
    step: a learner whose first host step is f (placed in host step f - 1) is placed at
    model step K (f - 1) and drives from K (f - 1) + 1, as under :class:`SubstepBackend`;
    a stay of s host steps lasts K s model steps."""

    def __init__(self, departures, substeps: int) -> None:
        self.departures, self.substeps = departures, substeps

    def due(self, step: int) -> list[tuple[str, int | None]]:
        host = (step - 1) // self.substeps + 1
        k = self.substeps
        return [(i, None if s is None else s * k) for i, s in self.departures.due(host)]

    def state(self) -> dict:
        return {**self.departures.state(), "substeps": self.substeps}
