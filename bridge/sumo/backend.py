"""The SUMO backend: the only module that imports libsumo (and, for --gui, traci).

SUMO (embedded through libsumo, one simulation per process) hosts every vehicle. The
learning vehicles depart normally onto a *depot* lane far outside the net and the driving
area (a hidden one the bridge adds through SUMO's options, :mod:`bridge.sumo.depot`),
are reported as pending, and are moved to their spawn one step later; from then on the
bridge moves them off-road with ``moveToXY(keepRoute=2)`` every step. Why this order:
a vehicle that has never been on a lane crashes SUMO (FCD output, road queries), and
an off-road vehicle that is not moved for one step turns invisible (bridge/sumo/SUMO.md).
A learner parked by on-arrival ``stop`` (:meth:`SumoBackend.park`) is written to its
place at speed 0 every step and sensed like SUMO's own vehicles. SUMO must not take a
learner away: one its collision handling or ``--time-to-teleport`` teleports or removes is
recorded (id, step, SUMO's reason), held at the model's state and re-added on the depot,
back in SUMO two steps later; SUMO's options stay the user's (why: :mod:`bridge.sumo.losses`).

Everything the model sees is read back from SUMO after each step and converted in
:mod:`bridge.core.units` (:mod:`bridge.sumo.reading`): the learners by getters (cheaper
than subscriptions: :func:`bridge.sumo.reading.getter_columns`); SUMO's bodies within the
sensing reach by context subscriptions (:mod:`bridge.sumo.sensing`), or with ``sense=all``
every vehicle by getters and every person by subscription. A departing vehicle's type is
read once, its size once per type; a body SUMO hides is not sensed (``reading.shown``).

With ``gui=True`` the same calls go through TraCI (``import traci``, the same API as
libsumo) to a ``sumo-gui`` process instead; the view is fitted to the driving polygon,
each learner gets its own colour and its destination is drawn as a disk of the arrival
radius in that colour (:mod:`bridge.sumo.view`; :meth:`SumoBackend.show_destinations`,
called by the coupling). Every command line SUMO starts with: :mod:`bridge.sumo.launch`.

``close()`` also clears libsumo's process-wide state that would crash the next simulation
in the same process (:class:`_RemoteControl`).
"""

from __future__ import annotations

import math
import tempfile
from collections import deque
from itertools import chain, repeat
from pathlib import Path

import libsumo
import numpy as np

from bridge.core.errors import BackendError, ConfigError
from bridge.core.units import model_to_sumo
from bridge.sim.backend import Snapshot
from bridge.sim.recording import loss_summary
from bridge.sumo import frames, launch, losses, placement, reading, sensing
from bridge.sumo.depot import ROUTE_ID, depot_type
from bridge.sumo.files import seconds
from bridge.sumo.launch import empty_args, free_port, gui_args, start_args
from bridge.sumo.placement import FREE_PLACEMENT
from bridge.sumo.reading import EMPTY, getter_columns, to_bodies
from bridge.sumo.scenario import SumoRun
from bridge.sumo.view import GuiView

VARIABLES = (libsumo.VAR_POSITION, libsumo.VAR_ANGLE, libsumo.VAR_SPEED)
POS, ANGLE, SPEED = VARIABLES
# What moves, read every step (a pending learner's subscription; then getters; the reach's
# context subscriptions). A type (a learner's depot twin has its size) is read once, as a
# vehicle departs or a person is first sensed, and each type's size once; a person
# subscription answers length and width for its *type*: sense=all's subscribe to it.
TYPE = libsumo.VAR_TYPE
# SUMO shows a passenger at its vehicle's position: the vehicle a person rides ("" on foot)
RIDING = libsumo.VAR_VEHICLE
SPEED_MODE_NONE = losses.SPEED_MODE_NONE  # no safety checks: setSpeed is obeyed exactly
STAY_PARAM = "bridge.stay"
# What libsumo raises: TraCIException for a refused call, FatalTraCIError when the
# simulation itself cannot go on (e.g. a flow reusing an existing vehicle id).
SUMO_ERRORS = (libsumo.TraCIException, libsumo.FatalTraCIError)


class _RemoteControl:
    """Mirrors the one piece of libsumo's process-wide state that outlives ``close()``.

    ``moveToXY`` registers the vehicle in libsumo's static
    ``Helper::myRemoteControlledVehicles`` (vehicle id -> ``MSVehicle*``), which only the
    next ``simulationStep`` empties (``Helper::postProcessRemoteControl``); ``close()``
    leaves it as it is. If a simulation is closed after moves and before its next step,
    the next simulation's first step looks each stale id up among *its* vehicles and, for
    a vehicle of the same name (the same scenario run again), calls into the freed
    vehicle of the closed one: a segmentation fault (with other names SUMO warns
    "Vehicle 'X' was removed though being controlled by TraCI" instead).

    The remedy keeps the closed run's outputs exact: a throwaway simulation on a one-edge
    net with no vehicles takes one step, in which every stale id is not found and the
    map is emptied.
    """

    pending = False  # moves issued since the last completed simulationStep (libsumo only)

    @classmethod
    def clear(cls) -> None:
        """Empty libsumo's remote-control map if moves are pending (no simulation open).

        A failure here must not hide the error that ended the run: the moves stay
        pending and the next :class:`SumoBackend` clears them before it starts.
        """
        if not cls.pending:
            return
        with tempfile.TemporaryDirectory(prefix="bridge-") as tmp:
            try:
                libsumo.start(empty_args(Path(tmp)))
                try:
                    libsumo.simulationStep()
                finally:
                    libsumo.close()
            except SUMO_ERRORS:
                return
        cls.pending = False


class SumoError(BackendError):
    """SUMO failed while running (libsumo's TraCIException, with what the bridge did)."""


class SumoBackend(losses.LossHandling, sensing.Sensing, frames.Frames):
    """A :class:`~bridge.sim.backend.Backend` on a running SUMO simulation.

    Args:
        run: the resolved scenario (learning types, scale, stay).
        out: where the bridge writes ``fcd.parquet`` (None: no FCD; :mod:`bridge.sumo.frames`).
        trace_every: FCD period in SUMO steps.
        extra_args: more SUMO options.
        gui: run ``sumo-gui`` through TraCI instead of libsumo (needs a display).
        fcd_begin: a resumed run's checkpoint time (s): the FCD's frames from it on.

    Raises:
        ConfigError: SUMO refused the scenario or an option (nothing is left running).
    """

    def __init__(
        self,
        run: SumoRun,
        out: Path | None = None,
        trace_every: int = 1,
        extra_args: list[str] = (),
        gui: bool = False,
        fcd_begin: float | None = None,
    ) -> None:
        self.run, self.scale = run, run.scale
        self.learning_types = set(run.scenario.learner_type_ids)
        self.sense_m = run.sense_m  # the sensing reach (m), None: every body (bridge.sumo.sensing)
        self.step_length = run.scenario.step_length
        self._placed: list[str] = []  # learners moved by the bridge, in placement order
        self._pending: list[str] = []  # learners on the depot, in order of departure
        # SUMO's vehicles and persons that departed and are there: id -> departure rank
        self._sensed, self._persons = {}, {}
        # learners parked by on-arrival stop: id -> (front x, y m, angle deg), written there
        # at speed 0 every step, sensed like SUMO's vehicles
        self._parked: dict[str, tuple[float, float, float]] = {}
        self._written: tuple = ((), None, None)  # the last write's ids, front, angle
        self._sent: list[tuple] = []  # the moves of this step: (ids, front, angle, speed)
        self._leave_at: dict[str, float] = {}
        self._seen_pending: dict[str, float] = {}  # when each learner was first pending
        self._stay: dict[str, float | None] = {}
        self._results: dict = {}  # the subscriptions: learners on the depot
        # the placed learners' (list read, front [n, 2], angle [n], speed [n]) after a step
        self._placed_columns: tuple = ([], None, None, None)
        self._ids: np.ndarray | None = None  # see _learner_ids; None: _placed changed
        self._ids_size: np.ndarray | None = None  # [2, n] lengths, widths (m) of _ids
        self._type: dict[str, str] = {}  # vehicle id -> vType id, read when it departs
        self._size: dict[str, tuple[float, float]] = {}  # vehicle id -> length, width (m)
        self._person_size: dict[str, tuple[float, float]] = {}
        self._person_results: dict = {}
        self._vehicles_seen = self._persons_seen = 0  # sensed bodies that departed
        self._open = False
        self.gui = gui
        self._view = GuiView()
        # the hidden depot's files, removed with this object (SUMO reads them as it runs)
        self._inputs = tempfile.TemporaryDirectory(prefix="bridge-sumo-")
        self._start_frames(out, trace_every, fcd_begin)
        args = start_args(run, list(extra_args), Path(self._inputs.name))
        self.api, said = libsumo, []  # or traci: the same API; what SUMO said at start
        try:
            if gui:
                self.api = _traci()
                self.api.start(gui_args(args, list(extra_args)), port=free_port())
            else:
                _RemoteControl.clear()
                with launch.holding_stderr() as said:
                    self.api.start(args)
        except SUMO_ERRORS as e:
            raise ConfigError(launch.refusal(run.scenario.config_file, said, e)) from None
        self._open = True
        self._bind_calls()
        self._losses = losses.Losses(self.api, ROUTE_ID)
        try:
            with _guard("preparing the learning vTypes and the sensing reach"):
                launch.check_hostable(self.api.simulation.getOption)
                self._prepare_types()
                self._match_m = placement.match_threshold(self.api, self.learning_types)
                domains = (libsumo.CMD_GET_VEHICLE_VARIABLE, libsumo.CMD_GET_PERSON_VARIABLE)
                self._start_sensing(VARIABLES, TYPE, RIDING, *domains)
            if gui:
                with _guard("fitting the view"):
                    self._view.fit(self.api, run.scenario.polygon_m)
            # The first step departs the learners of time `begin` onto the depot.
            self.advance()
        except BaseException:
            self.close()
            raise

    # -- the protocol ---------------------------------------------------------------

    @property
    def time(self) -> float:
        return self._time

    def read(self) -> Snapshot:
        """The state after the last step (no side effects: safe to call twice)."""
        ids = self._learner_ids()
        learners = EMPTY
        if self._placed:
            with _guard("reading the learners"):
                columns = self._placed_now()
            learners = to_bodies(self._placed, columns[1:], self._ids_size, self.scale, ids)
        with _guard("reading the sensed bodies"):
            sensed = self._sensed_bodies()
        return Snapshot(self._time, learners, sensed, tuple(self._pending))

    def place(self, ids, r, heading) -> None:
        """Move pending learners from the depot to their spawn, at rest."""
        ids = list(ids)
        if not ids:
            return
        length = np.array([self._size[i][0] for i in ids])
        zero = np.zeros((len(ids), 2))
        front, angle, speed = model_to_sumo(r, zero, heading, length, self.scale)
        with _guard("placing learners"):
            for vid in ids:
                self.api.vehicle.setType(vid, self._type[vid])  # its own, off the depot
                self.api.vehicle.setSpeedMode(vid, SPEED_MODE_NONE)
                self.api.vehicle.unsubscribe(vid)  # placed: read by getters (_vehicle_columns)
            self._move(ids, front, angle, speed)
            if self.gui:
                self._view.paint(self.api, ids)
        placed = set(ids)
        self._pending = [i for i in self._pending if i not in placed]
        self._placed = self._placed + ids
        self._ids = None
        for vid in ids:
            stay = self._stay.pop(vid, None)
            if stay is not None:
                # Placed now, visible from the next step: it stays `stay` seconds from then.
                self._leave_at[vid] = self._time + self.step_length + stay

    def commit(self) -> None:
        """The step that makes the initial placements visible."""
        self.advance()

    def state(self) -> dict:
        """What a checkpoint keeps beyond the learners: the parked ones' places."""
        return {
            "parked": {i: list(p) for i, p in self._parked.items()},
            "learner_losses": self._losses.state(),
        }

    def resume_at(self, time: float, ids, r, v, heading, pending, parked=None, lost=None) -> None:
        """Continue a run from its checkpoint, taken when SUMO's time was ``time``.

        SUMO restarts from the scenario: it is stepped on to one step before ``time``
        (SUMO-driven traffic replays from the same seed; departing learners wait on the
        depot), the checkpoint's learners are put back where they were, at their speed,
        and one more step makes them visible. Learners that had left by then are removed.

        Args:
            ids: the checkpoint's placed learners, in order; r, v, heading: ``[n, 2]``
                model units; pending: learners that were waiting for their spawn;
                parked: ``{id: (front x, y, angle)}`` of the parked learners (:meth:`state`);
                lost: the learner losses before the checkpoint (:meth:`state`).
        """
        ids = [str(i) for i in ids]
        parked = {str(i): tuple(p) for i, p in (parked or {}).items()}
        self._losses.restore(lost, set(ids) | set(parked))
        with _guard("fast-forwarding to the checkpoint"):
            while self._time < time - 1.5 * self.step_length:
                self.advance()
        if abs(self._time + self.step_length - time) > 0.5 * self.step_length:
            raise SumoError(f"the checkpoint's time {time:g} s is not a step of this scenario")
        missing = [i for i in ids if i not in self._pending]
        if missing:
            raise SumoError(f"the checkpoint's learner {missing[0]!r} is not in this scenario")
        keep = set(ids) | {str(i) for i in pending} | set(parked)
        length = np.array([self._size[i][0] for i in ids])
        front, angle, speed = model_to_sumo(r, v, heading, length, self.scale)
        with _guard("restoring learners"):
            for vid in [i for i in self._pending if i not in keep]:
                self.api.vehicle.unsubscribe(vid)  # it had left before the checkpoint
                self.api.vehicle.remove(vid)
            for vid in chain(ids, parked):
                self.api.vehicle.setType(vid, self._type[vid])  # as place() does
                self.api.vehicle.setSpeedMode(vid, SPEED_MODE_NONE)
                self.api.vehicle.unsubscribe(vid)  # read by getters, as in place()
            self._move(ids, front, angle, speed)
            self._parked = parked
            self._hold()
            for vid in ids:
                stay = self._stay.pop(vid, None)
                if stay is not None:  # as place() would have set it when it was admitted
                    self._leave_at[vid] = self._seen_pending[vid] + self.step_length + stay
        self._pending = [i for i in self._pending if i in keep and i not in set(ids) | set(parked)]
        self._placed, self._ids = list(ids), None
        self.advance()

    def write(self, ids, r, v, heading) -> None:
        """The model's motion of this step; learners whose stay is over leave instead."""
        if ids is self._ids:  # the array read() gave: its sizes and list are at hand
            length, ids = self._ids_size[0], self._placed
        else:
            length, ids = np.array([self._size[i][0] for i in ids]), list(ids)
        if self._parked:
            with _guard("holding parked learners"):
                self._hold()
        if not ids:
            return
        front, angle, speed = model_to_sumo(r, v, heading, length, self.scale)
        self._written = (ids, front, angle)
        # A learner leaves after `stay` seconds from its first visible step, counted
        # against the time of the state this step moves it to.
        now, stays = self._time + 1e-9, self._leave_at
        leaving = [i for i in ids if stays.get(i, math.inf) <= now] if stays else []
        gone = set(leaving)
        with _guard("moving learners"):
            skip = gone | self._hold_back(ids, front, angle, speed) if self._losses.held else gone
            self._move(ids, front, angle, speed, skip=skip)
            for vid in leaving:  # placed: it has no subscription to outlive it
                self._remove_learner(vid)
        if leaving:
            self._placed, self._ids = [i for i in self._placed if i not in gone], None
            for vid in leaving:
                self._leave_at.pop(vid, None)
                self._forget(vid)

    def remove(self, ids) -> None:
        """Learners leave now (on-arrival ``leave`` of a layout): removed from SUMO (those
        already gone, e.g. at the end of their stay this step, are skipped)."""
        placed = set(self._placed)
        ids = [vid for vid in ids if vid in placed]
        gone = set(ids)
        with _guard("removing learners"):
            for vid in ids:  # placed: no subscription (see write)
                self._remove_learner(vid)
        self._placed, self._ids = [i for i in self._placed if i not in gone], None
        for vid in gone:
            self._leave_at.pop(vid, None)
            self._forget(vid)

    def park(self, ids) -> None:
        """Learners stop where this step's write put them (on-arrival ``stop``): no longer
        driven, they are written to that place at speed 0 every step and sensed as SUMO's
        vehicles are, until the run ends (their ``bridge.stay`` no longer applies)."""
        written, front, angle = self._written
        row = {vid: k for k, vid in enumerate(written)}
        gone = [vid for vid in ids if vid in row and vid in self._placed]
        with _guard("parking learners"):
            for vid in gone:
                k = row[vid]
                self._parked[vid] = (float(front[k, 0]), float(front[k, 1]), float(angle[k]))
                h = self._losses.held.get(vid)
                if h is None:
                    self.api.vehicle.setSpeed(vid, 0.0)  # this step's move ends at rest
                else:  # held at that place until it is back
                    h.role, h.state = "parked", (*self._parked[vid], 0.0)
        stopped = set(gone)
        self._rows = None  # they are sensed from now on
        self._placed, self._ids = [i for i in self._placed if i not in stopped], None
        for vid in gone:
            self._leave_at.pop(vid, None)

    def _hold(self) -> None:
        """Parked learners to their places at speed 0 (an off-road vehicle not moved for
        one step turns invisible)."""
        move, set_speed = self.api.vehicle.moveToXY, self.api.vehicle.setSpeed
        if self.api is libsumo:
            _RemoteControl.pending = True
        held = self._losses.held
        for vid, (x, y, a) in self._parked.items():
            if held and vid in held and not self._back(vid):
                continue  # not yet back in SUMO (bridge.sumo.losses)
            move(vid, "", -1, x, y, a, FREE_PLACEMENT, self._match_m)
            set_speed(vid, 0.0)

    def quiet_steps(self, limit: int, drifting: bool = False) -> int:
        """1 (of ``limit`` >= 1) where the placed learners sense nobody (``drifting``: the
        caller moves them), nobody is pending, parked, leaving or held and no GUI: a fast
        lane step; else 0."""
        if self._pending or self._parked or self._leave_at or self._losses.held or self.gui:
            return 0
        with _guard("reading the sensed bodies"):  # (once a step: read() takes them then)
            return min(limit, 1) if drifting or self._sensed_rows() is None else 0

    def skip(self, steps: int) -> None:
        """:meth:`advance` over the ``steps`` :meth:`quiet_steps` allowed (one at most)."""
        for _ in range(steps):
            self.advance()

    def type_of(self, ids) -> list[str]:
        """The vType id of each learner (pending or placed)."""
        return [self._type[i] for i in ids]

    def advance(self) -> None:
        """One SUMO step; then register departures and arrivals and read everything."""
        with _guard("simulationStep"):
            self._step()
            self._time = self.api.simulation.getTime()
            departed = self.api.simulation.getDepartedIDList()
            arrived = self.api.simulation.getArrivedIDList()
            teleported = self.api.simulation.getStartingTeleportIDList()
            learning, held = self.learning_types, self._losses.held
            if teleported or held or any(self._type.get(v) in learning for v in arrived):
                self._catch_losses(arrived, teleported)
            vehicle, gone = self.api.vehicle, set(arrived) if arrived else ()
            for vid in departed:
                if vid in gone:
                    continue  # departed and gone within the same step
                kind = self._type[vid] = str(vehicle.getTypeID(vid))
                self._size[vid] = self._type_size(kind)
                if kind not in learning:
                    self._sensed[vid] = self._vehicles_seen  # (its rank: read() keeps the order)
                    self._vehicles_seen += 1
                    continue
                h = held.get(vid)
                if h is not None and h.role != "pending":
                    h.stage = losses.READY  # re-added and departed: the next write moves it
                    continue
                vehicle.subscribe(vid, VARIABLES)  # while it waits on the depot
                vehicle.setType(vid, depot_type(kind))  # there as its twin (depot_type)
                self._pending.append(vid)
                self._seen_pending[vid] = self._time
                self._stay[vid] = self._stay_of(vid) if h is None else self._repend(vid)
            persons_in = self.api.simulation.getDepartedPersonIDList()
            persons_out = self.api.simulation.getArrivedPersonIDList()
            if self.sense_m is None:
                self._subscribe_persons(persons_in)
            self._results = vehicle.getAllSubscriptionResults()
        for k, pid in enumerate(persons_in, self._persons_seen):
            self._persons[pid] = k
        self._persons_seen += len(persons_in)
        for vid in arrived:
            if vid in held:
                continue  # being re-added
            self._sensed.pop(vid, None)
            self._leave_at.pop(vid, None)
            self._forget(vid)
        for pid in persons_out:
            self._persons.pop(pid, None)
            self._person_size.pop(pid, None)
            self._person_rows.pop(pid, None)
        self._losses.settle()
        self._sent, self._rows = [], None
        self._read_placed()
        # Sensed vehicles stay registered until they arrive, since SUMO hides a car while
        # it teleports; `read` reports whoever SUMO shows now (see _others).
        res = self._results  # the pending learners' subscriptions
        # all(map(...)) runs in C: the list is rebuilt only when someone left
        if not all(map(res.__contains__, self._pending)):
            self._pending = [i for i in self._pending if i in res]
        with _guard("writing the FCD"):
            self._record()

    def end_report(self) -> dict:
        """For the summary, before :meth:`close`: SUMO's bodies that departed and those
        the learners sensed (:meth:`sensed_counts`), by kind, and the vehicles SUMO could
        not insert by now (their depart time passed)."""
        with _guard("listing the vehicles that never departed"):
            waiting = [str(v) for v in self.api.simulation.getPendingVehicles()]
            self._refused(waiting)
        departed = {"vehicles": self._vehicles_seen, "persons": self._persons_seen}
        return {
            "departed": departed,
            "sensed": self.sensed_counts(departed),
            "never_departed": waiting,
            **loss_summary(self._losses.events),
        }

    def close(self) -> None:
        """Close SUMO (writes its outputs); idempotent."""
        if not self._open:
            return
        self._open = False
        try:
            self.api.close()
        except SUMO_ERRORS:
            pass  # already closed by SUMO itself (an error or the end of the simulation)
        finally:
            self._close_frames()
        if self.api is libsumo:
            _RemoteControl.clear()

    def show_destinations(self, ids, dest) -> None:
        """GUI: each learner's destination (model units ``[n, 2]``) drawn as a disk of the
        arrival radius in its colour (:meth:`bridge.sumo.view.GuiView.show`), whenever the
        coupling's destinations change (``Coupling(on_destinations=...)``); else nothing."""
        if not self.gui:
            return
        radius = self.run.config.world.arrival_radius * self.scale.metres
        dest_m = np.asarray(dest, float) * self.scale.metres
        with _guard("drawing destinations"):
            self._view.show(self.api, ids, dest_m, radius)

    def bare_step(self) -> None:
        """Benchmark baseline: the libsumo work of one step without the model.

        Reads every placed learner (the three getters of :meth:`_vehicle_columns`, as
        plain floats, with no conversion at all), moves it to where SUMO has it
        (moveToXY + setSpeed), steps and reads the subscriptions: the adapter's own calls
        (:meth:`_bind_calls`, :meth:`_send`), so the baseline is as cheap as they get.
        """
        ids = self._placed
        if self.api is libsumo:
            _RemoteControl.pending = True
        if ids:
            x, y = zip(*map(self._get_position, ids), strict=True)
            self._send(ids, x, y, map(self._get_angle, ids), map(self._get_speed, ids))
        self._step()
        self._time = self.api.simulation.getTime()
        self._results = self.api.vehicle.getAllSubscriptionResults()
        self._placed_columns, self._rows = ([], None, None, None), None  # read() reads again

    # -- pieces ---------------------------------------------------------------------

    def _step(self) -> None:
        """``simulationStep``: it processes (and so forgets) every move issued before it."""
        self.api.simulationStep()
        if self.api is libsumo:
            _RemoteControl.pending = False

    def _bind_calls(self) -> None:
        """The per-vehicle calls of every step, bound once.

        With libsumo these are the extension's own functions (``libsumo._libsumo``), which
        the ``libsumo.vehicle`` methods only forward to through a Python frame each (two
        calls per learner per step); through TraCI, the API's.
        """
        raw = getattr(self.api, "_libsumo", None)
        if raw is not None:
            self._move_to_xy, self._set_speed = raw.vehicle_moveToXY, raw.vehicle_setSpeed
            self._get_position, self._get_angle = raw.vehicle_getPosition, raw.vehicle_getAngle
            self._get_speed = raw.vehicle_getSpeed
        else:
            v = self.api.vehicle
            self._move_to_xy, self._set_speed = v.moveToXY, v.setSpeed
            self._get_position, self._get_angle = v.getPosition, v.getAngle
            self._get_speed = v.getSpeed

    def _move(self, ids, front, angle, speed, skip=frozenset()) -> None:
        """moveToXY + setSpeed of each vehicle not in ``skip`` (SUMO's frame: front ``[n,
        2]`` m, angle ``[n]`` degrees, speed ``[n]`` m/s)."""
        if self.api is libsumo:
            _RemoteControl.pending = True  # before the first move: it may fail half-way
        ids = list(ids)
        # plain floats in one conversion per array
        cols = [
            front[:, 0].tolist(),
            front[:, 1].tolist(),
            np.asarray(angle).tolist(),
            np.asarray(speed).tolist(),
        ]
        if any(len(c) != len(ids) for c in cols):
            raise ValueError(f"{len(ids)} ids for {[len(c) for c in cols]} values")
        self._sent.append((ids, cols))  # the state a learner SUMO loses in this step had
        if skip:
            keep = [k for k, vid in enumerate(ids) if vid not in skip]
            ids = [ids[k] for k in keep]
            cols = [[c[k] for k in keep] for c in cols]
        self._send(ids, *cols)

    def _send(self, ids: list[str], x, y, angle, speed) -> None:
        """moveToXY + setSpeed of each of ``ids``, from iterables of plain floats in the
        same order: the calls mapped in C (no Python loop), keepRoute passed by position
        (SWIG parses keywords at a cost on every call)."""
        n = len(ids)
        route, lane, keep_route = repeat("", n), repeat(-1, n), repeat(FREE_PLACEMENT, n)
        match = repeat(self._match_m, n)  # (bridge.sumo.placement)
        deque(map(self._move_to_xy, ids, route, lane, x, y, angle, keep_route, match), 0)
        deque(map(self._set_speed, ids, speed), 0)

    def _forget(self, vid: str) -> None:
        """Drop what was read of a vehicle when it departed (it has left)."""
        self._type.pop(vid, None)
        self._size.pop(vid, None)

    def _stay_of(self, vid: str) -> float | None:
        """A vehicle's own ``bridge.stay`` param (s), else the scenario's, else None."""
        text = self.api.vehicle.getParameter(vid, STAY_PARAM)
        if not text:
            return self.run.stay
        try:
            stay = seconds(text)  # (as SUMO reads times: clock format too)
        except ValueError:
            stay = math.nan
        if not (math.isfinite(stay) and stay > 0):
            raise SumoError(f"vehicle '{vid}': {STAY_PARAM}={text!r} must be a number > 0")
        return stay

    def _vehicle_columns(self, ids: list[str]) -> tuple:
        """``(ids, front, angle, speed)`` of vehicles by getters
        (:func:`bridge.sumo.reading.getter_columns`)."""
        return getter_columns(ids, self._get_position, self._get_angle, self._get_speed)

    def _read_placed(self) -> None:
        """After a step: read the placed learners (:meth:`_vehicle_columns`).

        A held learner (:mod:`bridge.sumo.losses`) is read at the state the model last
        gave it. One SUMO no longer knows without having teleported or removed it (someone
        else's call) or no longer shows (not moved for a step) has left: it is dropped from
        the placed, the coupling frees its slot, and the loss is recorded (``vanished``).
        """
        ids = self._placed
        if not ids:
            self._placed_columns = (ids, None, None, None)
            return
        try:
            columns = self._learner_columns(ids)
        except SUMO_ERRORS:
            with _guard("reading the learners"):
                columns = self._learner_columns(self._known(ids))
        columns = reading.shown(*columns)
        if columns[0] is not ids:  # (shown returns the same list when it drops no one)
            kept = set(columns[0])
            for vid in ids:
                if vid not in kept:
                    why = "SUMO no longer knows or shows it (not teleported, removed or arrived)"
                    self._losses.record(vid, self._time, "vanished", why)
            self._placed, self._ids = columns[0], None
        self._placed_columns = columns

    def _placed_now(self) -> tuple:
        """``(ids, front, angle, speed)`` of the placed learners: as read after the step,
        or read now if some were placed since."""
        columns = self._placed_columns
        if columns[0] is not self._placed:
            columns = self._learner_columns(self._placed)
        return columns

    def _others_known(self, ids: list[str]) -> tuple:
        """:meth:`_vehicle_columns` of ``ids``, less (and forgetting) those SUMO no longer
        knows."""
        try:
            return self._vehicle_columns(ids)
        except SUMO_ERRORS:
            known = self._known(ids)
            for vid in set(ids).difference(known):
                self._sensed.pop(vid, None)
                self._parked.pop(vid, None)
                self._forget(vid)
            return self._vehicle_columns(known)

    def _known(self, ids: list[str]) -> list[str]:
        """Those of ``ids`` SUMO still knows (one removed by someone else's call between
        steps is not among the step's arrived; its getters raise)."""
        known = []
        for vid in ids:
            if vid in self._losses.held:
                known.append(vid)  # the bridge knows it: it is on its way back
                continue
            try:
                self.api.vehicle.getTypeID(vid)
            except SUMO_ERRORS:
                continue
            known.append(vid)
        return known

    def _learner_ids(self) -> np.ndarray:
        """The placed learners' ids, one array object while they stay the same (the loop
        keys its slot lookup on that identity, as for the standalone world)."""
        if self._ids is None:
            self._ids = np.array(self._placed, dtype=object)
            size = self._size
            # rows, not columns: each a contiguous array, as the conversions take them
            rows = np.array([size[i] for i in self._placed], np.float64).reshape(-1, 2)
            self._ids_size = np.ascontiguousarray(rows.T)
        return self._ids


def _traci():
    """The TraCI client (same API as libsumo), its exceptions added to SUMO_ERRORS."""
    global SUMO_ERRORS
    try:
        import traci
    except ImportError:
        raise ConfigError("--gui needs the traci package (pip install traci)") from None
    SUMO_ERRORS = tuple(dict.fromkeys(SUMO_ERRORS + (traci.TraCIException, traci.FatalTraCIError)))
    return traci


class _guard:
    """Turns libsumo's exceptions into :class:`SumoError`, naming what was done."""

    def __init__(self, what: str) -> None:
        self.what = what

    def __enter__(self):
        return self

    def __exit__(self, kind, error, tb) -> bool:
        if kind is not None and issubclass(kind, SUMO_ERRORS):
            raise SumoError(f"SUMO failed while {self.what}: {error}") from None
        return False
