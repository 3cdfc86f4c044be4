"""Per-body layouts: given starts, goal lists and what a body does on its last arrival.

A :class:`Layout` replaces the random first spawn of a run (the encounter presets, the
circle benchmark, and a SUMO scenario's per-vehicle ``bridge.start``, ``bridge.heading``,
``bridge.goals``, ``bridge.on_arrival`` params: :func:`bridge.sumo.scenario.scenario_layout`,
the same in ``bridge run`` and ``bridge kinematic --scenario``). Each body starts
at a given centre and heading, drives to its goals in order, and when it reaches its last
goal does what ``on_arrival`` says:

- ``redraw``: a new destination drawn uniformly in the polygon from the world stream (the
  paper's rule, the default), and from then on redrawn at every arrival;
- ``next``: the goal list again from its first goal (a patrol);
- ``stop``: the body parks where it arrived, at rest; it is no longer driven and learns
  no more but stays sensed (an obstacle) until the run ends (in SUMO the adapter writes it
  to its place at speed 0 every step);
- ``leave``: the body leaves the world.

A layout is either *positional* (row ``k`` for the ``k``-th body of the first admission,
the presets and benchmarks) or *keyed* (``ids`` given: row ``k`` for the body ``ids[k]``,
or, when ``ids[k]`` is one of ``flows``, for every body ``ids[k].N`` of that flow, SUMO's
flow vehicle ids). A keyed row applies whenever its body is admitted, at any step (a
scenario's learners departing at different times); a keyed body whose start is taken (a
body or another start of the same admission closer than the spawn clearance) waits,
unplaced, until it is free, as SUMO holds back a vehicle whose departure position is taken.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bridge.core.errors import ConfigError
from bridge.model.network import N_RECEIVERS, N_SENDERS

ON_ARRIVAL = ("redraw", "next", "stop", "leave")


def _points(value, name: str, n: int | None) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"layout {name} must be numbers") from None
    if a.ndim != 2 or a.shape[1] != 2 or (n is not None and len(a) != n):
        want = f"[{n}, 2]" if n is not None else "[k, 2]"
        raise ConfigError(f"layout {name} must have shape {want}, got {list(a.shape)}")
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"layout {name} has non-finite coordinates")
    return a


def _empty(value) -> bool:
    """An empty goal list (``[]``, ``()``, a ``[0, 2]`` array); non-sequences are not."""
    try:
        return len(value) == 0
    except TypeError:
        return False


@dataclass(frozen=True)
class Layout:
    """Given first placements of ``n`` bodies (model units), in the order of the backend's
    pending ids.

    Attributes:
        r: ``[n, 2]`` start centres.
        heading: ``[n, 2]`` start headings (normalised here unless unit already; none zero).
        dest: ``[n, 2]`` first goals.
        W, b: optional given networks ``[n, 26, 28]``, ``[n, 26]`` (default: fresh ones
            drawn from the network stream, as for a random spawn).
        goals: optional per body the goals after the first, a tuple of ``n`` arrays
            ``[k_i, 2]`` (k_i may be 0); default none.
        on_arrival: one of :data:`ON_ARRIVAL` for every body, or a tuple of ``n``.
        ids: optional, a keyed layout: the body (or flow) id of each row, distinct.
        flows: the ids that name flows (each row of theirs serves every ``id.N``).

    Raises:
        ConfigError: naming the field, for any malformed or non-finite entry.
    """

    r: np.ndarray
    heading: np.ndarray
    dest: np.ndarray
    W: np.ndarray | None = None
    b: np.ndarray | None = None
    goals: tuple | None = None
    on_arrival: str | tuple[str, ...] = "redraw"
    ids: tuple[str, ...] | None = None
    flows: frozenset[str] = frozenset()

    def __post_init__(self) -> None:
        r = _points(self.r, "r", None)
        n = len(r)
        if n < 1:
            raise ConfigError("layout r needs at least one body")
        heading = _points(self.heading, "heading", n)
        norm = np.hypot(heading[:, 0], heading[:, 1])
        if not np.all(norm > 0):
            raise ConfigError(f"layout heading of body {int(np.argmin(norm))} is zero")
        set_ = object.__setattr__
        set_(self, "r", r)
        # unit headings are kept as given, bit for bit (the presets' trajectories)
        off = np.abs(norm - 1.0) > 1e-12
        set_(self, "heading", np.where(off[:, None], heading / norm[:, None], heading))
        set_(self, "dest", _points(self.dest, "dest", n))
        if (self.W is None) != (self.b is None):
            raise ConfigError("layout W and b must be given together")
        if self.W is not None:
            try:
                W, b = np.asarray(self.W, np.float64), np.asarray(self.b, np.float64)
            except (TypeError, ValueError):
                raise ConfigError("layout W, b must be numbers") from None
            if W.shape != (n, N_RECEIVERS, N_SENDERS) or b.shape != (n, N_RECEIVERS):
                raise ConfigError(
                    f"layout W, b must have shapes [{n}, {N_RECEIVERS}, "
                    f"{N_SENDERS}], [{n}, {N_RECEIVERS}]"
                )
            if not (np.all(np.isfinite(W)) and np.all(np.isfinite(b))):
                raise ConfigError("layout W, b have non-finite entries")
        goals = self.goals
        if goals is None:
            goals = tuple(np.zeros((0, 2)) for _ in range(n))
        elif isinstance(goals, np.ndarray) and goals.ndim == 3:
            goals = tuple(goals)  # [n, k, 2]: the same number of goals for every body
        elif not isinstance(goals, (list, tuple)):
            raise ConfigError(
                "layout goals must be a list of one [k, 2] array per body, "
                f"got {type(goals).__name__}"
            )
        if len(goals) != n:
            raise ConfigError(f"layout goals needs one list per body ({n}), got {len(goals)}")
        goals = tuple(
            np.zeros((0, 2)) if _empty(g) else _points(g, f"goals[{i}]", None)
            for i, g in enumerate(goals)
        )
        set_(self, "goals", goals)
        on = self.on_arrival
        if not isinstance(on, (str, list, tuple)):
            raise ConfigError(
                "layout on_arrival must be one of "
                f"{', '.join(ON_ARRIVAL)} or one per body, got {on!r}"
            )
        on = (on,) * n if isinstance(on, str) else tuple(on)
        if len(on) != n:
            raise ConfigError(f"layout on_arrival needs one entry per body ({n}), got {len(on)}")
        for i, o in enumerate(on):
            if o not in ON_ARRIVAL:
                raise ConfigError(
                    f"layout on_arrival[{i}] must be one of {', '.join(ON_ARRIVAL)}, got {o!r}"
                )
        set_(self, "on_arrival", on)
        if self.ids is None:
            if self.flows:
                raise ConfigError("layout flows needs ids (a keyed layout)")
            return
        if isinstance(self.ids, str) or not all(isinstance(i, str) for i in self.ids):
            raise ConfigError("layout ids must be a sequence of strings, one per body")
        ids = tuple(self.ids)
        if len(ids) != n:
            raise ConfigError(f"layout ids needs one id per body ({n}), got {len(ids)}")
        if len(set(ids)) != n:
            raise ConfigError(f"layout ids repeats {next(i for i in ids if ids.count(i) > 1)!r}")
        flows = frozenset(self.flows)
        if not flows <= set(ids):
            raise ConfigError(f"layout flows names {sorted(flows - set(ids))[0]!r}, not an id")
        set_(self, "ids", ids)
        set_(self, "flows", flows)

    def row(self, vid: str) -> int | None:
        """A keyed layout's row for body ``vid`` (its own, else its flow's), or None."""
        index = self.__dict__.get("_index")
        if index is None:
            index = {i: k for k, i in enumerate(self.ids or ())}
            object.__setattr__(self, "_index", index)
        k = index.get(vid)
        if k is None and self.flows:
            flow, dot, number = vid.rpartition(".")
            if dot and number.isdigit() and flow in self.flows:
                k = index[flow]
        return k

    def to_state(self) -> dict:
        """The layout as JSON-able lists (a checkpoint's ``meta``); :meth:`from_state`."""
        out = {
            "r": self.r.tolist(),
            "heading": self.heading.tolist(),
            "dest": self.dest.tolist(),
            "goals": [g.tolist() for g in self.goals],
            "on_arrival": list(self.on_arrival),
            "ids": self.ids,
            "flows": sorted(self.flows),
        }
        if self.W is not None:
            out.update(W=self.W.tolist(), b=self.b.tolist())
        return out

    @staticmethod
    def from_state(state: dict) -> Layout:
        s = dict(state)
        s["ids"] = None if s.get("ids") is None else tuple(s["ids"])
        s["flows"] = frozenset(s.get("flows", ()))
        s["goals"] = tuple(np.asarray(g, np.float64).reshape(-1, 2) for g in s["goals"])
        return Layout(**s)

    def routed(self, k: int) -> bool:
        """Row ``k`` needs its goals tracked (more than one goal, or not ``redraw``)."""
        return len(self.goals[k]) > 0 or self.on_arrival[k] != "redraw"

    def __len__(self) -> int:
        return len(self.r)

    def route(self, i: int) -> np.ndarray:
        """Body ``i``'s goals in order: ``[1 + k_i, 2]``."""
        return np.concatenate((self.dest[i : i + 1], self.goals[i]))

    @property
    def plain(self) -> bool:
        """Every body redraws after its only goal: the paper's rule, nothing to track."""
        return all(len(g) == 0 for g in self.goals) and set(self.on_arrival) == {"redraw"}


#: the name the encounter presets and the SUMO scenarios use
InitialPlacement = Layout
