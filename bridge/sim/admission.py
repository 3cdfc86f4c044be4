"""Who enters where: the start, heading, first destination and route of each learner the
backend has pending (MODEL.md section 11).

Three ways, in this order: a positional :class:`~bridge.sim.layout.Layout` consumed by the
first admission (the presets and benchmarks); a keyed layout whose rows apply whenever
their body is admitted (a scenario's learners), a body whose start is taken waiting for a
later step; else the paper's random spawn in the driving area from the world stream. The
networks are the coupling's business (:meth:`bridge.sim.coupling.Coupling._networks`):
an :class:`Entry` only carries the ones a layout gives.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bridge.core.area import Area
from bridge.core.errors import ConfigError
from bridge.core.world import SpawnGrid, draw_spawns
from bridge.sim.layout import Layout


@dataclass(frozen=True)
class Entry:
    """The learners admitted in one step.

    Attributes:
        ids: the admitted ids, in the backend's pending order (less any still waiting).
        r, heading, dest: ``[k, 2]`` starts, unit headings, first destinations.
        W, b: the layout's networks ``[k, 26, 28]``, ``[k, 26]``, or None (drawn).
        routes: ``(id, goals [g, 2], on_arrival)`` of each admitted body with a route.
    """

    ids: list[str]
    r: np.ndarray
    heading: np.ndarray
    dest: np.ndarray
    W: np.ndarray | None = None
    b: np.ndarray | None = None
    routes: tuple = ()


class Admission:
    """The admissions of one run.

    Args:
        area: where random spawns and destinations are drawn.
        clearance: no start closer than this to a car or sensed body (model units).
        initial: a positional layout (the first admission's) or a keyed one, or None.
    """

    def __init__(self, area: Area, clearance: float, initial: Layout | None = None) -> None:
        self.area, self.clearance = area, clearance
        keyed = initial is not None and initial.ids is not None
        self.initial = None if keyed else initial
        self.layouts = initial if keyed else None  # for the whole run, resumed ones too
        self.waiting: list[str] = []  # keyed learners whose start was taken at last look

    def admit(self, pending, occupied: np.ndarray, rng: np.random.Generator) -> Entry | None:
        """The entry of the ``pending`` ids, or None when all of them wait.

        Args:
            occupied: ``[p, 2]`` positions a start must keep the clearance from.
            rng: the world stream (random spawns only).
        """
        if self.initial is not None:
            return self._positional(list(pending))
        grid = SpawnGrid(occupied, self.clearance)
        if self.layouts is not None:
            return self._keyed(pending, grid)
        pos, head, dest = draw_spawns(self.area, rng, grid, len(pending))
        return Entry(list(pending), pos, head, dest)

    def _positional(self, ids: list[str]) -> Entry:
        """The first admission from the positional layout (no world-stream draws)."""
        init, self.initial = self.initial, None
        if len(init.r) != len(ids):
            raise ConfigError(f"layout has {len(init.r)} cars for {len(ids)} pending")
        routes = (
            ()
            if init.plain
            else tuple((i, init.route(j), init.on_arrival[j]) for j, i in enumerate(ids))
        )
        dest = np.asarray(init.dest, dtype=np.float64).reshape(-1, 2)
        r, head = np.asarray(init.r, float), np.asarray(init.heading, float)
        return Entry(ids, r, head, dest, init.W, init.b, routes)

    def _keyed(self, pending, grid: SpawnGrid) -> Entry | None:
        """Pending learners from their rows of the keyed layout (no world-stream draws);
        one whose start is taken waits, pending, for a later step."""
        lay = self.layouts
        ids, rows, self.waiting = [], [], []
        for i in pending:
            k = lay.row(i)
            if k is None:
                raise ConfigError(
                    f"learner {i!r} has no row in the layout (give every learner one, or none)"
                )
            if grid.clear_of(lay.r[k]):
                grid.add(lay.r[k])
                ids.append(i)
                rows.append(k)
            else:
                self.waiting.append(i)
        if not ids:
            return None
        at = np.array(rows)
        routes = tuple(
            (i, lay.route(k), lay.on_arrival[k])
            for i, k in zip(ids, rows, strict=True)
            if lay.routed(k)
        )
        W, b = (lay.W[at], lay.b[at]) if lay.W is not None else (None, None)
        return Entry(ids, lay.r[at], lay.heading[at], lay.dest[at], W, b, routes)
