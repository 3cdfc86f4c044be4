"""Learning state of every particle slot, stacked: the leading axis is the slot.

A slot is free when ``alive`` is False; spawns take the lowest free slot, removals free
theirs. The positions and velocities are not here: the backend owns them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from bridge.model.network import N_HIDDEN, N_RECEIVERS, N_SENDERS


@dataclass(frozen=True)
class Population:
    """Per-slot learning state.

    Attributes:
        ids: ``[c]`` str ('' where free).
        alive: ``[c]`` bool.
        W: ``[c, 26, 28]``; b: ``[c, 26]``; h: ``[c, 24]`` hidden state.
        dest: ``[c, 2]`` destination R (model units).
        dest_step: ``[c]`` int, the step at which the current R was drawn.
    """

    ids: np.ndarray
    alive: np.ndarray
    W: np.ndarray
    b: np.ndarray
    h: np.ndarray
    dest: np.ndarray
    dest_step: np.ndarray

    @staticmethod
    def empty(capacity: int, dtype=np.float64) -> Population:
        return Population(
            ids=np.full(capacity, "", dtype=object),
            alive=np.zeros(capacity, dtype=bool),
            W=np.zeros((capacity, N_RECEIVERS, N_SENDERS), dtype=dtype),
            b=np.zeros((capacity, N_RECEIVERS), dtype=dtype),
            h=np.zeros((capacity, N_HIDDEN), dtype=dtype),
            dest=np.zeros((capacity, 2)),
            dest_step=np.zeros(capacity, dtype=np.int64),
        )

    def slots_of(self, ids) -> np.ndarray:
        """Slot index of each id ``[n]``; raises KeyError for an unknown id."""
        index = dict(zip(self.ids.tolist(), range(len(self.ids)), strict=True))
        index.pop("", None)
        return np.fromiter(map(index.__getitem__, ids), dtype=np.int64, count=len(ids))

    @property
    def alive_ids(self) -> list[str]:
        return [str(i) for i in self.ids[self.alive]]

    def add(self, ids, W, b, dest, step: int) -> Population:
        """New particles with fresh networks (h = 0) in the lowest free slots."""
        pop = self
        free = np.flatnonzero(~pop.alive)
        if len(free) < len(ids):
            pop = pop._grown(len(pop.ids) + len(ids) - len(free))
            free = np.flatnonzero(~pop.alive)
        k = free[: len(ids)]
        new = {f.name: getattr(pop, f.name).copy() for f in dataclasses.fields(pop)}
        new["ids"][k] = list(ids)
        new["alive"][k] = True
        new["W"][k], new["b"][k], new["h"][k] = W, b, 0.0
        new["dest"][k], new["dest_step"][k] = dest, step
        return Population(**new)

    def remove(self, ids) -> Population:
        k = self.slots_of(ids)
        new = {f.name: getattr(self, f.name).copy() for f in dataclasses.fields(self)}
        new["ids"][k], new["alive"][k] = "", False
        return Population(**new)

    def _grown(self, capacity: int) -> Population:
        grown = Population.empty(max(capacity, 2 * len(self.ids)), self.W.dtype)
        c = len(self.ids)
        new = {}
        for f in dataclasses.fields(self):
            a = getattr(grown, f.name)
            a[:c] = getattr(self, f.name)
            new[f.name] = a
        return Population(**new)
