"""A SUMO run's ``fcd.parquet``, written by the bridge from what it reads of SUMO every
step: the learners and the bodies they sensed, not the whole city.

SUMO's own FCD output visits every loaded vehicle and every edge's persons every step,
however few bodies it writes (bridge/sumo/SUMO.md): its cost grows with the city. The
bridge already reads, after each SUMO step, every learner (placed by getters, parked by
getters, pending from its subscription) and the bodies it senses (:mod:`bridge.sumo.sensing`);
a frame is those values as SUMO gave them, in SUMO's frame (front-bumper centre m,
navigational degrees, m/s, the vType id) and SUMO's tabular layout
(:data:`bridge.sim.recording.SUMO_FCD_SCHEMA`), so the analysis reads it as it reads
SUMO's own. A person's row carries its SUMO id and its type (a vType of vClass
``pedestrian``), as SUMO's tabular FCD writes persons.

Which bodies (``--fcd-radius M``: :attr:`bridge.core.config.OutputConfig.fcd_radius`):
every learner, and each sensed body whose position lies within M metres of a learner's
(front bumpers, as SUMO's ``--device.fcd.radius`` measured); None: every sensed body.
Which steps: SUMO labels a step's output by the time it started (the state after
``simulationStep`` from t is written at t); the frames are ``begin + step``, then every
``every`` steps (``--trace-every`` in SUMO steps), the learners' spawns first (their
departure onto the depot, at ``begin``, is no frame); a resumed run writes the frames
from the checkpoint's time on and keeps the earlier run's before it. Within a frame: the
placed learners, the parked ones, the pending ones, then the sensed bodies in the order
the learners sense them. The whole city's FCD stays SUMO's: ``-- --fcd-output FILE``.

The mixin's methods run inside the backend's guards; nothing here imports libsumo.
"""

from __future__ import annotations

import numpy as np

from bridge.sim.recording import SumoFcdWriter
from bridge.sumo.reading import shown, subscription_columns

#: centres of the radius test per block (memory: rows x block x 2 floats)
BLOCK = 256


def within(points: np.ndarray, centres: np.ndarray, radius_m: float) -> np.ndarray:
    """``[n]`` bool: which ``points [n, 2]`` (m) lie within ``radius_m`` (> 0) of one of
    ``centres [m, 2]``."""
    keep = np.zeros(len(points), dtype=bool)
    r2 = radius_m * radius_m
    for k in range(0, len(centres), BLOCK):
        d = points[:, None, :] - centres[None, k : k + BLOCK, :]
        keep |= ((d * d).sum(2) <= r2).any(1)
    return keep


class FrameClock:
    """Which SUMO steps are frames, in SUMO's integer milliseconds (bridge/sumo/SUMO.md).

    Args:
        begin_s, step_s: the scenario's begin and step length (s).
        every: a frame every this many steps.
        first_s: the first frame's time (s): None for ``begin + step``; a resumed run's
            checkpoint time (the grid stays the uninterrupted run's).
    """

    def __init__(self, begin_s: float, step_s: float, every: int, first_s=None) -> None:
        self.step_ms = round(step_s * 1000)
        self.grid_ms = round(begin_s * 1000) + self.step_ms
        self.first_ms = self.grid_ms if first_s is None else round(first_s * 1000)
        self.period_ms = max(1, int(every)) * self.step_ms

    def frame(self, time_s: float) -> float | None:
        """The frame's time (s) of the state after the step that ended at ``time_s`` (s,
        SUMO's ``getTime``), or None if that step is no frame."""
        ms = round(time_s * 1000) - self.step_ms
        if ms < self.first_ms or (ms - self.grid_ms) % self.period_ms:
            return None
        return ms / 1000.0  # SUMO's own STEPS2TIME: the label SUMO writes


class Frames:
    """The :class:`~bridge.sumo.backend.SumoBackend`'s part in writing ``fcd.parquet``.

    Needs of the backend: ``run``, ``_time``, ``_placed``, ``_placed_now``, ``_parked``,
    ``_parked_columns``, ``_pending``, ``_results``, ``_type``, ``_sensed_rows`` and the
    subscription keys ``_sense_keys``.
    """

    def _start_frames(self, out, every: int, first_s=None) -> None:
        """Frames into ``out`` (None: no FCD) every ``every`` SUMO steps, from
        ``first_s`` (s; None: a fresh run's first frame). The file is opened at the first
        frame: a run that fails before it (a checkpoint that does not fit) leaves an
        earlier run's FCD as it was."""
        scn, output = self.run.scenario, self.run.config.output
        self._fcd_out, self._fcd = out, None
        self._fcd_radius = output.fcd_radius
        self._fcd_resume = first_s
        self._clock = FrameClock(scn.begin, scn.step_length, every, first_s)

    def _record(self) -> None:
        """After a step: its frame, if it is one."""
        if self._fcd_out is None:
            return
        time = self._clock.frame(self._time)
        if time is None:
            return
        ids, front, angle, speed = self._learner_frame()
        types = [self._type[i] for i in ids]
        rows = self._sensed_rows()
        if rows is not None:
            keep = np.ones(len(rows.ids), dtype=bool)
            if self._parked:  # (written among the learners)
                keep = np.array([i not in self._parked for i in rows.named], dtype=bool)
            radius = self._fcd_radius
            if radius is not None:
                keep &= within(rows.front, front, radius) if radius > 0 and len(ids) else False
            k = np.flatnonzero(keep).tolist()
            if k:
                ids = ids + [rows.ids[j] for j in k]
                types = types + [rows.types[j] for j in k]
                front = np.concatenate((front, rows.front[k]))
                angle = np.concatenate((angle, rows.angle[k]))
                speed = np.concatenate((speed, rows.speed[k]))
        if not ids:
            return
        if self._fcd is None:
            flush = self.run.config.output.flush_every
            self._fcd = SumoFcdWriter(self._fcd_out, flush, self._fcd_resume)
        self._fcd.write(time, ids, front, angle, speed, types)

    def _learner_frame(self) -> tuple:
        """``(ids, front [n, 2], angle [n], speed [n])`` of every learner: placed, parked,
        pending (on the depot, from their subscriptions)."""
        parts = []
        if self._placed:
            parts.append(self._placed_now())
        if self._parked:
            parts.append(self._parked_columns())
        if self._pending:
            pos, angle, speed = self._sense_keys[:3]
            parts.append(subscription_columns(self._results, self._pending, pos, angle, speed))
        if not parts:
            return [], np.empty((0, 2)), np.empty(0), np.empty(0)
        ids = [i for p in parts for i in p[0]]
        # a learner SUMO hides (not yet back in it) is no row, as in SUMO's own FCD
        return shown(ids, *(np.concatenate([p[k] for p in parts]) for k in (1, 2, 3)))

    def _close_frames(self) -> None:
        """Publish ``fcd.parquet`` (idempotent)."""
        fcd, self._fcd, self._fcd_out = self._fcd, None, None
        if fcd is not None:
            fcd.close()
