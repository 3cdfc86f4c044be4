"""An FCD file analysed streamed: memory bounded by a block of time steps, not the file.

:func:`analyse_fcd` reads the FCD in blocks of whole time steps
(:func:`bridge.analysis.fcd.iter_fcd`), finds each block's pairs frame by frame
(:func:`bridge.analysis.encounters.pair_steps`, one k-d tree per frame) and keeps of them
only what is still open: an encounter that reaches the block's last frame is carried
into the next block, every other one is finished (its encounter, its collisions) and its
pair-steps dropped. Memory: one block's bodies and pairs, the open encounters, the
results; never all pairs of the file. The results equal those of
:func:`bridge.analysis.runs.analyse` on the whole states table (an encounter is a run of
consecutive frames of one pair, so splitting the frames between runs changes nothing).

Pairs (``pairs``): ``"learners"`` (default) keeps only pairs with a learner in them
(:class:`bridge.analysis.bodies.Bodies`); ``"all"`` also SUMO's bodies among themselves,
which SUMO's own models let overlap (:data:`SUMO_PAIRS_NOTE`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from bridge.analysis.bodies import Bodies
from bridge.analysis.encounters import collisions, encounters, pair_runs, pair_steps
from bridge.analysis.fcd import BLOCK_ROWS, fcd_centres, iter_fcd
from bridge.analysis.runs import pair_metrics, states_from_fcd

PAIRS = ("learners", "all")
COLLISION_COLUMNS = {  # an empty collisions table
    "a": np.zeros(0, dtype=object),
    "b": np.zeros(0, dtype=object),
    "t_start": np.zeros(0),
    "t_end": np.zeros(0),
    "pair_steps": np.zeros(0, dtype=np.int64),
    "min_distance": np.zeros(0),
}
SUMO_PAIRS_NOTE = (
    "note: --pairs all also pairs SUMO's own vehicles and persons among themselves; SUMO's "
    "models let vehicles on a junction's overlapping internal lanes and pedestrians "
    "sharing a sidewalk stripe overlap, so such overlaps are not collisions in SUMO's "
    "sense (SUMO reports its own: --collision-output)"
)


@dataclass(frozen=True)
class FcdAnalysis:
    """What :func:`analyse_fcd` found.

    Attributes:
        collisions, encounters: as :func:`bridge.analysis.encounters.collisions` and
            ``encounters`` give them for the whole file.
        metrics: :func:`bridge.analysis.runs.pair_metrics` plus ``pairs``, ``learners``,
            ``fcd_vehicles``, ``fcd_persons`` and the collision events by kind.
        ids: every body id of the FCD; t_range: ``(first, last)`` time.
        blocks: the blocks read.
        most_open: the most pair-steps carried from one block to the next (those of the
            encounters still going on at the block's end: all that is kept of pairs).
    """

    collisions: pd.DataFrame
    encounters: pd.DataFrame
    metrics: dict
    ids: frozenset
    t_range: tuple[float, float]
    blocks: int
    most_open: int


def passengers(raw: pd.DataFrame, persons) -> np.ndarray:
    """``[m]`` bool: the rows of persons riding a vehicle. SUMO writes a passenger at its
    vehicle's position (bridge/sumo/SUMO.md), so a person row whose time, x and y equal a
    vehicle row's, as written, is one; a walker never sits exactly on a vehicle's front.

    Args:
        raw: FCD rows of whole time steps, positions as written.
        persons: the person types.
    """
    person = raw["type"].isin(persons).to_numpy()
    if not person.any() or person.all():
        return np.zeros(len(raw), dtype=bool)
    where = pd.MultiIndex.from_arrays([raw["time"], raw["x"], raw["y"]])
    return person & where.isin(where[~person])


def block_states(raw: pd.DataFrame, bodies: Bodies, first_frame: int) -> pd.DataFrame:
    """The states table of one block of FCD rows (centres, sizes; frames numbered from
    ``first_frame``) with a ``learner`` column."""
    st = states_from_fcd(fcd_centres(raw, bodies.lengths), bodies.lengths, bodies.widths)
    st["frame"] += first_frame
    is_learner = (
        np.ones(len(raw), dtype=bool)
        if bodies.learners is None
        else raw["type"].isin(bodies.learners).to_numpy()
    )
    st["learner"] = is_learner  # (raw is time-sorted: states_from_fcd kept its order)
    return st


class _Tally:
    """The running counts of the streamed analysis."""

    def __init__(self, bodies: Bodies) -> None:
        self.bodies = bodies
        self.learners, self.vehicles, self.persons = set(), set(), set()
        self.passengers: set[str] = set()  # persons seen riding (those rows left out)
        self.passenger_rows = 0
        self.frames = self.rows = self.overlap = self.blocks = self.most_open = 0
        self.t_range = (math.inf, -math.inf)

    def add(self, raw: pd.DataFrame, st: pd.DataFrame, ps: pd.DataFrame, mine) -> None:
        ids = raw[["id", "type"]].drop_duplicates("id")
        person = ids["type"].isin(self.bodies.persons).to_numpy()
        self.persons.update(ids["id"][person])
        self.vehicles.update(ids["id"][~person])
        self.learners.update(raw["id"][st["learner"].to_numpy()].unique())
        self.rows += int(len(raw) if mine is None else mine.sum())
        self.frames += len(np.unique(st["frame"].to_numpy()))
        self.overlap += int(ps["overlap"].sum())
        self.blocks += 1
        t = raw["time"].to_numpy()
        self.t_range = (min(self.t_range[0], float(t[0])), max(self.t_range[1], float(t[-1])))


def analyse_fcd(
    path, bodies: Bodies, pairs: str = "learners", net=None, rows: int = BLOCK_ROWS
) -> FcdAnalysis:
    """Collisions, encounters, passing sides and the traffic-rule test of an FCD file,
    streamed (see the module docstring).

    Args:
        path: the FCD file (any form :func:`bridge.analysis.fcd.iter_fcd` reads).
        bodies: sizes, learners and persons.
        pairs: ``"learners"`` (pairs with a learner in them; the sides and the rule test
            of the learners only) or ``"all"`` (every pair, every body's passes).
        net: the net converting geo FCD.
        rows: rows per block of a tabular FCD.

    Raises:
        ConfigError: a type without size, an unreadable FCD.
    """
    only = pairs == "learners"
    tally = _Tally(bodies)
    done_enc, done_col, open_ps = [], [], None
    for raw in iter_fcd(path, net, rows):
        bodies.check(raw["type"].unique(), path)
        raw, riders = _on_foot(raw, bodies.persons)
        tally.passengers.update(riders)
        tally.passenger_rows += len(riders)
        st = block_states(raw, bodies, tally.frames)
        mine = st["learner"].to_numpy() if only else None
        ps = pair_steps(st, 2.0 * bodies.car_length, bodies.car_width, mine)
        tally.add(raw, st, ps, mine)
        last = int(st["frame"].iloc[-1])
        ps = ps if open_ps is None else pd.concat([open_ps, ps], ignore_index=True)
        ps = ps.sort_values(["a", "b", "frame"], kind="stable", ignore_index=True)
        run = pair_runs(ps)
        ends = np.full(run.max() + 1 if len(run) else 0, -1)
        np.maximum.at(ends, run, ps["frame"].to_numpy())
        going = ends[run] == last  # an encounter the next block may go on with
        done = ps[~going].reset_index(drop=True)
        if len(done):  # (each finished before `last`: the record went on after it)
            done_enc.append(encounters(done, 0, last))
            done_col.append(collisions(done))
        open_ps = ps[going].reset_index(drop=True)
        tally.most_open = max(tally.most_open, len(open_ps))
    if open_ps is not None and len(open_ps):
        done_enc.append(encounters(open_ps, 0, tally.frames - 1))
        done_col.append(collisions(open_ps))
    return _finish(tally, done_enc, done_col, only)


def _finish(tally: _Tally, done_enc: list, done_col: list, only: bool) -> FcdAnalysis:
    """The tables and metrics of a streamed analysis from its finished pieces."""
    enc = pd.concat(done_enc, ignore_index=True) if done_enc else encounters(pd.DataFrame())
    enc = enc.sort_values(["t_closest", "a", "b"], ignore_index=True)
    col = pd.concat(done_col, ignore_index=True) if done_col else pd.DataFrame(COLLISION_COLUMNS)
    col = col.sort_values(["a", "b", "t_start"], kind="stable", ignore_index=True)
    cars = tally.learners if only else tally.vehicles | tally.persons
    m = pair_metrics(
        enc,
        col,
        overlap_steps=tally.overlap,
        car_frames=tally.rows,
        cars=len(cars),
        frames=tally.frames,
        close=tally.bodies.car_length,
        of=tally.learners if only else None,
    )
    m["pairs"] = "learners" if only else "all"
    m["learners"] = len(tally.learners)
    m["fcd_vehicles"], m["fcd_persons"] = len(tally.vehicles), len(tally.persons)
    m["fcd_passengers"], m["fcd_passenger_rows"] = len(tally.passengers), tally.passenger_rows
    n_person = col["a"].isin(tally.persons).astype(int) + col["b"].isin(tally.persons)
    for k, name in enumerate(("vehicle_vehicle", "vehicle_person", "person_person")):
        m[f"{name}_collision_events"] = int((n_person == k).sum())
    ids = frozenset(tally.vehicles | tally.persons)
    return FcdAnalysis(col, enc, m, ids, tally.t_range, tally.blocks, tally.most_open)


def fcd_rows(path, bodies: Bodies, keep, net=None, rows: int = BLOCK_ROWS) -> pd.DataFrame:
    """The states rows of an FCD file that ``keep`` picks, streamed (for the figures).

    Args:
        keep: ``states block -> [m] bool``.
    """
    parts, frames = [], 0
    for raw in iter_fcd(path, net, rows):
        bodies.check(raw["type"].unique(), path)
        st = block_states(_on_foot(raw, bodies.persons)[0], bodies, frames)
        frames = int(st["frame"].iloc[-1]) + 1
        parts.append(st[np.asarray(keep(st), dtype=bool)])
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()


def _on_foot(raw: pd.DataFrame, persons) -> tuple[pd.DataFrame, pd.Series]:
    """``(raw less its passengers' rows, the ids of those rows)`` (:func:`passengers`)."""
    rider = passengers(raw, persons)
    if not rider.any():
        return raw, raw["id"].iloc[:0]
    return raw[~rider].reset_index(drop=True), raw["id"][rider]
