"""The small protocol every host world speaks, and the standalone kinematic world.

A backend owns the positions and velocities; the coupling loop owns the learning. Each
step the loop reads a :class:`Snapshot`, computes, writes the motion back and advances.
All values crossing this protocol are model units, car centres, unit headings.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


class BackendError(RuntimeError):
    """The host world failed mid-run (e.g. SUMO); the run ends with status ``error``."""


@dataclass(frozen=True)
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


@dataclass(frozen=True)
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
    """The host world seen from the coupling loop."""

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
        later: ``[(step, id), ...]`` learners that depart later: each is pending from the
            frame before ``step`` and so, admitted then, visible from frame ``step`` (as a
            SUMO vehicle departing at that step), in this order within a step.
        stays: ``{id: steps}``: a learner leaves that many steps after its first visible
            step (instead of that step's move, as ``bridge.stay`` in SUMO).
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
        later=(),
        stays: dict[str, int] | None = None,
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
        self._later = sorted(((int(k), str(i)) for k, i in later), key=lambda e: e[0])
        self._stays = dict(stays or {})
        self._leave_at: dict[str, int] = {}  # id -> frame whose move it leaves instead of
        self._committed = frame > 0  # placements before commit() are visible at frame 0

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
        """What a checkpoint keeps beyond the bodies: departures to come, stays running."""
        return {"later": [list(e) for e in self._later], "leave_at": dict(self._leave_at)}

    def restore_state(self, state: dict) -> None:
        self._later = [(int(k), str(i)) for k, i in state.get("later", [])]
        self._leave_at = {str(i): int(f) for i, f in state.get("leave_at", {}).items()}

    def _release(self) -> None:
        """Learners departing at the next frame become pending (admitted this frame)."""
        due = self.frame + 1
        n = 0
        while n < len(self._later) and self._later[n][0] <= due:
            n += 1
        if n:
            self._pending.extend(i for _, i in self._later[:n])
            del self._later[:n]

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
        s, n = self.sensed, int(k.sum())
        self.sensed = Bodies(
            np.concatenate((s.ids, np.array(self._ids, dtype=object)[k])),
            np.concatenate((s.r.reshape(-1, 2), self._r[k])),
            np.concatenate((s.v.reshape(-1, 2), np.zeros((n, 2)))),
            np.concatenate((s.heading.reshape(-1, 2), self._h[k])),
            np.concatenate((s.length, np.full(n, self.car_length))),
            np.concatenate((s.width, np.full(n, self.car_width))),
        )
        for i in ids:
            self._leave_at.pop(i, None)  # parked until the run ends
        self.remove(list(ids))

    def _learners(self) -> Bodies:
        n = len(self._ids)
        if self._ids_array is None or len(self._ids_array) != n:
            # one array object while the set is unchanged, so ``write`` can skip the lookup
            self._ids_array = np.array(self._ids, dtype=object)
        return Bodies(
            self._ids_array,
            self._r.copy(),
            self._v.copy(),
            self._h.copy(),
            np.full(n, self.car_length),
            np.full(n, self.car_width),
        )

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
        self._release()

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
        if self._later:
            self._release()

    def close(self) -> None:
        if self.fcd is not None:
            self._record()
            self.fcd.close()
            self.fcd = None
