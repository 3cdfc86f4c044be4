"""Learning state of every particle slot, stacked: the leading axis is the slot.

A slot is free when ``alive`` is False; spawns take the lowest free slot, removals free
theirs. The positions and velocities are not here: the backend owns them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from bridge.model.network import INIT_STD, N_HIDDEN, N_RECEIVERS, N_SENDERS, init_parameters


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


class Origins:
    """Where each particle's initial network (its W, b at admission; h starts at 0) comes
    from, kept so that a diverged particle can be given it back bit for bit.

    A drawn network is not stored: its admission batch is (the network stream's state
    before :func:`~bridge.model.network.init_parameters` drew the batch, and the batch
    size), and the particle's row in it; :meth:`initial` draws the batch again. That costs
    two dicts per live particle and one stream state per batch still referenced, instead
    of 754 floats per particle (0.6 GB at n = 10^5). A network given by a layout is kept
    as given (layouts are small).
    """

    def __init__(self, state: dict | None = None) -> None:
        state = state or {}
        self.batches: dict[int, dict] = {int(k): v for k, v in state.get("batches", {}).items()}
        self.drawn: dict[str, tuple[int, int]] = {
            str(i): (int(k), int(j)) for i, (k, j) in state.get("drawn", {}).items()
        }
        self.given: dict[str, tuple[np.ndarray, np.ndarray]] = {
            str(i): (np.asarray(W, np.float64), np.asarray(b, np.float64))
            for i, (W, b) in state.get("given", {}).items()
        }
        self._next = max(self.batches, default=-1) + 1

    def draw(self, rng: np.random.Generator, ids) -> tuple[np.ndarray, np.ndarray]:
        """:func:`~bridge.model.network.init_parameters` for ``ids`` from ``rng``,
        recording each one's batch and row."""
        k, self._next = self._next, self._next + 1
        self.batches[k] = {"state": rng.bit_generator.state, "count": len(ids)}
        for j, i in enumerate(ids):
            self.given.pop(str(i), None)
            self.drawn[str(i)] = (k, j)
        return init_parameters(rng, len(ids))

    def keep(self, ids, W: np.ndarray, b: np.ndarray) -> None:
        """Networks given (a layout's): ``W [k, 26, 28]``, ``b [k, 26]``, kept as copies."""
        for j, i in enumerate(ids):
            self.drawn.pop(str(i), None)
            self.given[str(i)] = (np.array(W[j], np.float64), np.array(b[j], np.float64))

    def forget(self, ids) -> None:
        """Particles that left; a batch nobody references any more is dropped."""
        for i in ids:
            self.drawn.pop(str(i), None)
            self.given.pop(str(i), None)
        used = {k for k, _ in self.drawn.values()}
        for k in [k for k in self.batches if k not in used]:
            del self.batches[k]

    def initial(self, pid: str) -> tuple[np.ndarray, np.ndarray]:
        """``(W [26, 28], b [26])`` float64 that particle ``pid`` was admitted with."""
        if pid in self.given:
            return self.given[pid]
        k, j = self.drawn[pid]
        batch = self.batches[k]
        state = batch["state"]
        rng = np.random.Generator(getattr(np.random, state["bit_generator"])())
        rng.bit_generator.state = state
        # init_parameters' draws in their order, skipped in chunks (the batch's W all
        # first, then its b): memory stays small whatever the batch
        w = N_RECEIVERS * N_SENDERS
        W = _draws_after(rng, j * w, w).reshape(N_RECEIVERS, N_SENDERS)
        b = _draws_after(rng, (batch["count"] - j - 1) * w + j * N_RECEIVERS, N_RECEIVERS)
        return W, b

    def state(self) -> dict:
        """JSON-ready: what :class:`Origins` takes back."""
        return {
            "batches": {str(k): v for k, v in self.batches.items()},
            "drawn": {i: list(kj) for i, kj in self.drawn.items()},
            "given": {i: [W.tolist(), b.tolist()] for i, (W, b) in self.given.items()},
        }


def _draws_after(rng: np.random.Generator, skip: int, take: int, chunk: int = 1 << 20):
    """``take`` draws of init_parameters' Normal(0, INIT_STD) after ``skip`` of them."""
    while skip > 0:
        rng.normal(0.0, INIT_STD, size=min(skip, chunk))
        skip -= chunk
    return rng.normal(0.0, INIT_STD, size=take)
