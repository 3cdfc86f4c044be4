"""The small protocol every host world speaks, and the standalone kinematic world.

A backend owns the positions and velocities; the coupling loop owns the learning. Each
step the loop reads a :class:`Snapshot`, computes, writes the motion back and advances.
All values crossing this protocol are model units, car centres, unit headings.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from bridge.sim.departures import Departures


# Bodies and Snapshot are built every step: plain (not frozen) dataclasses, whose
# construction costs a ninth of a frozen one's; nobody assigns their fields.
@dataclass(eq=False)
class Bodies:
    """A set of cars at one instant (model units, centres).

    Attributes:
        ids: ``[p]`` str.
        r, v, heading: ``[p, 2]``.
        length, width: ``[p]``.
    """

    ids: np.ndarray
    r: np.ndarray
    v: np.ndarray
    heading: np.ndarray
    length: np.ndarray
    width: np.ndarray

    @staticmethod
    def empty() -> Bodies:
        z = np.zeros((0, 2))
        return Bodies(np.zeros(0, dtype=object), z, z, z, np.zeros(0), np.zeros(0))

    def __len__(self) -> int:
        return len(self.ids)

    def then(self, other: Bodies) -> Bodies:
        """These bodies, then ``other``'s (either itself when the other is empty)."""
        if not len(other):
            return self
        if not len(self):
            return other
        fields = [f.name for f in dataclasses.fields(self)]
        return Bodies(*(np.concatenate((getattr(self, f), getattr(other, f))) for f in fields))


@dataclass(eq=False)
class Snapshot:
    """What the backend reports at the start of a step.

    Attributes:
        time: backend time (model units for the kinematic world, seconds for SUMO).
        learners: placed learning vehicles, in a stable order.
        sensed: every other body (SUMO-driven vehicles, persons), sensed but not learning.
        pending: ids of learning vehicles that appeared and need a spawn position.
    """

    time: float
    learners: Bodies
    sensed: Bodies
    pending: tuple[str, ...] = ()


class Backend(Protocol):
    """The host world seen from the coupling loop.

    A backend may also offer the fast lane's calls (:mod:`bridge.sim.lane`):
    ``quiet_steps(limit, drifting=False)``, how many of the next steps only its learners
    move in (``drifting``: its sensed bodies may move too, the caller moving them), and
    ``skip(steps)``, which advances over them; one whose sensed bodies move at their
    velocity over quiet steps also offers ``drift()`` (how:
    :data:`bridge.model.burst.Drift`) and ``take(steps, ids, r, v, heading, velocities)``
    (the learners' state after the steps, their velocity after each) instead of
    ``write`` and ``skip``.
    """

    def read(self) -> Snapshot:
        """The state at the start of the step."""

    def place(self, ids: list[str], r: np.ndarray, heading: np.ndarray) -> None:
        """Put pending learners at their spawn (v = 0); visible from the next step."""

    def commit(self) -> None:
        """Make placements visible before the first step (SUMO: one simulation step)."""

    def write(self, ids: np.ndarray, r: np.ndarray, v: np.ndarray, heading: np.ndarray) -> None:
        """The model's motion of this step for placed learners ``[n, 2]``."""

    def advance(self) -> None:
        """Move time on by one step."""

    def close(self) -> None:
        """Release everything (idempotent)."""


class KinematicBackend:
    """The standalone world: a backend that simply keeps what the model writes.

    It can also carry scripted sensed bodies that move at constant velocity, and
    learners may join (``add``) and leave (``remove``) between steps.

    Args:
        ids: learning vehicle ids, pending until placed.
        car_length, car_width: size of learning cars (model units).
        eps: time step.
        sensed: optional scripted bodies (they move r += eps v every step).
        fcd: optional writer with ``write(frame, time, ids, r, heading, speed, length, types)``.
        departures: optional, who enters when (:class:`bridge.sim.departures.Departures`:
            ``due(step)`` gives ``(id, stay steps or None)``), instead of ``ids``: each is
            pending from the frame before its step and so, admitted then, visible from that
            step, as a SUMO vehicle departing then; with a stay it leaves that many steps
            after its first visible step (instead of that step's move, as ``bridge.stay``).
    """

    def __init__(
        self,
        ids: list[str],
        car_length: float,
        car_width: float,
        eps: float = 1.0,
        sensed: Bodies | None = None,
        fcd=None,
        frame: int = 0,
        departures: Departures | None = None,
    ) -> None:
        self.car_length, self.car_width, self.eps = car_length, car_width, eps
        self.frame = frame
        self._ids: list[str] = []
        self._r = np.zeros((0, 2))
        self._v = np.zeros((0, 2))
        self._h = np.zeros((0, 2))
        self._pending: list[str] = list(ids)
        self.sensed = sensed if sensed is not None else Bodies.empty()
        self.fcd = fcd
        self._recorded: int | None = None
        self._ids_array: np.ndarray | None = None
        self._departures = departures
        self._stays: dict[str, int] = {}  # id -> stay steps, until placed
        self._leave_at: dict[str, int] = {}  # id -> frame whose move it leaves instead of
        self._committed = frame > 0  # placements before commit() are visible at frame 0
        self._parked: list[str] = []  # the last of the sensed bodies: parked learners
        if departures is not None and frame == 0:
            self._release(0)

    @property
    def time(self) -> float:
        """Model time of the current frame (frame x eps, free of accumulated rounding)."""
        return self.frame * self.eps

    def restore(self, ids, r, v, heading) -> None:
        """Set the placed learners directly (resume from a checkpoint)."""
        self._ids = list(ids)
        self._ids_array = None
        self._r, self._v, self._h = (np.array(a, dtype=np.float64) for a in (r, v, heading))
        self._pending = []

    def state(self) -> dict:
        """What a checkpoint keeps beyond the learners: departures to come, stays running,
        parked learners (``[id, x, y, hx, hy]``)."""
        s, k = self.sensed, len(self.sensed) - len(self._parked)
        parked = [
            [i, *r, *h]
            for i, r, h in zip(self._parked, s.r[k:].tolist(), s.heading[k:].tolist(), strict=True)
        ]
        d = self._departures
        return {
            "departures": None if d is None else d.state(),
            "stays": dict(self._stays),
            "leave_at": dict(self._leave_at),
            "parked": parked,
        }

    def restore_state(self, state: dict) -> None:
        if state.get("departures") is not None:
            self._departures = Departures.from_state(state["departures"])
        self._stays = {str(i): int(n) for i, n in state.get("stays", {}).items()}
        self._leave_at = {str(i): int(f) for i, f in state.get("leave_at", {}).items()}
        parked = state.get("parked", [])
        if parked:
            p = np.array([row[1:] for row in parked], dtype=np.float64)
            self._add_parked([str(row[0]) for row in parked], p[:, :2], p[:, 2:])

    def _release(self, step: int) -> None:
        """Learners whose first step is ``step`` (or before) become pending."""
        if self._departures is None:
            return
        for i, stay in self._departures.due(step):
            self._pending.append(i)
            if stay is not None:
                self._stays[i] = stay

    def add(self, ids: list[str]) -> None:
        self._pending.extend(ids)

    def remove(self, ids: list[str]) -> None:
        keep = np.array([i not in set(ids) for i in self._ids], dtype=bool)
        self._ids = [i for i, k in zip(self._ids, keep, strict=True) if k]
        self._ids_array = None
        self._r, self._v, self._h = self._r[keep], self._v[keep], self._h[keep]
        self._pending = [i for i in self._pending if i not in set(ids)]

    def park(self, ids: list[str]) -> None:
        """Stop learners where they are: from now on they are sensed bodies at rest
        (on-arrival ``stop``), keeping their id, heading and size."""
        gone = set(ids)
        k = np.array([i in gone for i in self._ids], dtype=bool)
        self._add_parked(list(np.array(self._ids, dtype=object)[k]), self._r[k], self._h[k])
        for i in ids:
            self._leave_at.pop(i, None)  # parked until the run ends
        self.remove(list(ids))

    def _add_parked(self, ids: list[str], r: np.ndarray, heading: np.ndarray) -> None:
        """Bodies at rest appended to the sensed ones (parked learners come last)."""
        s, n = self.sensed, len(ids)
        self.sensed = Bodies(
            np.concatenate((s.ids, np.array(ids, dtype=object))),
            np.concatenate((s.r.reshape(-1, 2), r)),
            np.concatenate((s.v.reshape(-1, 2), np.zeros((n, 2)))),
            np.concatenate((s.heading.reshape(-1, 2), heading)),
            np.concatenate((s.length, np.full(n, self.car_length))),
            np.concatenate((s.width, np.full(n, self.car_width))),
        )
        self._parked += ids

    def _learners(self) -> Bodies:
        n = len(self._ids)
        if self._ids_array is None or len(self._ids_array) != n:
            # one array object while the set is unchanged, so ``write`` can skip the lookup;
            # the sizes with it (read-only: every snapshot of this set shares them)
            self._ids_array = np.array(self._ids, dtype=object)
            self._sizes = tuple(np.full(n, x) for x in (self.car_length, self.car_width))
            for a in self._sizes:
                a.flags.writeable = False
        return Bodies(self._ids_array, self._r.copy(), self._v.copy(), self._h.copy(), *self._sizes)

    def read(self) -> Snapshot:
        self._record()
        return Snapshot(self.time, self._learners(), self.sensed, tuple(self._pending))

    def place(self, ids, r, heading) -> None:
        placed = set(ids)
        self._pending = [i for i in self._pending if i not in placed]
        self._ids.extend(ids)
        self._ids_array = None
        self._r = np.concatenate((self._r, np.asarray(r, float).reshape(-1, 2)))
        self._v = np.concatenate((self._v, np.zeros((len(ids), 2))))
        self._h = np.concatenate((self._h, np.asarray(heading, float).reshape(-1, 2)))
        if self._stays:
            visible = self.frame + 1 if self._committed else self.frame
            for i in ids:
                if i in self._stays:
                    self._leave_at[i] = visible + self._stays.pop(i)

    def commit(self) -> None:
        self._committed = True
        self._release(self.frame + 1)

    def write(self, ids, r, v, heading) -> None:
        if ids is self._ids_array:
            self._r, self._v, self._h = (np.array(a, dtype=np.float64) for a in (r, v, heading))
        else:
            index = {i: k for k, i in enumerate(self._ids)}
            k = np.array([index[i] for i in ids], dtype=np.int64)
            self._r[k], self._v[k], self._h[k] = r, v, heading
        if self._leave_at:
            leaving = [i for i in self._ids if self._leave_at.get(i, self.frame + 1) <= self.frame]
            if leaving:
                for i in leaving:
                    del self._leave_at[i]
                self.remove(leaving)

    def _record(self) -> None:
        """Write the state at the current time to the FCD, once per time (as SUMO does)."""
        if self.fcd is None or self._recorded == self.frame:
            return
        if not self._ids and not len(self.sensed):
            return  # nothing placed yet (before the spawn), as SUMO writes no empty frame
        if not self.fcd.wants(self.frame):
            return
        self._recorded = self.frame
        s = self.sensed
        ids = np.concatenate((np.array(self._ids, dtype=object), s.ids))
        r = np.concatenate((self._r, s.r))
        h = np.concatenate((self._h, s.heading))
        speed = np.hypot(*np.concatenate((self._v, s.v)).T)
        lengths = np.concatenate((np.full(len(self._ids), self.car_length), s.length))
        types = ["autonomous"] * len(self._ids) + ["sensed"] * len(s)
        self.fcd.write(self.frame, self.time, ids, r, h, speed, lengths, types)

    def advance(self) -> None:
        if len(self.sensed):
            s = self.sensed
            self.sensed = Bodies(s.ids, s.r + self.eps * s.v, s.v, s.heading, s.length, s.width)
        self.frame += 1
        self._release(self.frame + 1)

    def quiet_steps(self, limit: int, drifting: bool = False) -> int:
        """How many of the next ``limit`` steps only the learners move in: nobody sensed
        (``drifting``: the caller moves them), pending, leaving or still to depart (else
        0), and no FCD frame after the current one (which :meth:`read` records) before
        the last of them."""
        if (len(self.sensed) and not drifting) or self._pending or self._leave_at:
            return 0
        if self._departures:
            return 0
        if self.fcd is not None:
            every = getattr(self.fcd, "every", 1)
            limit = min(limit, every - self.frame % every)
        return limit

    def skip(self, steps: int) -> None:
        """:meth:`advance` ``steps`` times over steps :meth:`quiet_steps` allowed."""
        self.frame += steps

    def close(self) -> None:
        if self.fcd is not None:
            self._record()
            self.fcd.close()
            self.fcd = None
