"""Learners SUMO takes off the road, and their way back: the loss half of the SUMO backend
(:mod:`bridge.sumo.backend`, which hands in libsumo or traci; nothing here imports them).

A learner moved with ``moveToXY`` every step is exempt from most of SUMO's collision
handling: on a lane, a vehicle moved within the last 10 s is never a collision participant
under ``--collision.action teleport`` (measured: one moved once is hit 10 s later) and
never removed under ``remove``. Not from all of it: SUMO 1.28 teleports a learner captured
onto a bidirectional (``bidi``) lane after a "frontal collision" (measured, tests/
test_lost.py), and one that waited on a lane longer than ``--time-to-teleport`` (speed <
0.1 m/s; measured); by SUMO's source also after a junction collision
(``--collision.check-junctions``) or a collision with a person
(``--intermodal-collision.action teleport|remove``), which skip the exemption. A teleported
learner is past the end of its one-edge route at once, so SUMO removes it ("teleports
beyond arrival edge"). SUMO has no per-vehicle exemption (a vehicle's collision immunity
is internal), and ``--collision.action`` or ``--time-to-teleport`` would change what SUMO
does with its own traffic too.

So the bridge restores every learner SUMO teleports or removes, keeping SUMO's options as
the user wrote them: from the step SUMO lists it (starting teleports, arrivals) it is
*held* at the state the model last gave it, re-added on the depot (``vehicle.add``, the
way it first departed) once SUMO has let it go, and moved back to the model's state the
step after it departs there, so it is absent from SUMO for two steps and the model never
loses it. The learning vTypes get ``speedDev`` 0 at start (the backend), so a re-added
learner draws no speed factor from the random stream SUMO's own vehicles draw theirs from
(measured: with the deviation, one ``vehicle.add`` changed the trips of SUMO's cars).

Each event (:meth:`Losses.record`) is a dict: ``id``, ``time_s`` (SUMO's time after the
step), ``kind`` (:data:`bridge.sim.recording.LOSS_KINDS`), ``reason`` (SUMO's, with whom
it collided), ``restored``; the coupling adds ``step``. The summary lists them
(``learner_losses``, :func:`bridge.sim.recording.loss_summary`).
"""

from __future__ import annotations

from itertools import chain

from bridge.sumo.reading import with_held

SPEED_MODE_NONE = 0  # no safety checks: setSpeed is obeyed and read back exactly
#: the stages of a held learner: SUMO still has it (teleporting), re-added on the depot
#: (not yet departed), departed there (moved back by the next write), moved back (shown
#: after the next step)
LEAVING, ADDED, READY, MOVED = "leaving", "added", "ready", "moved"


class Held:
    """One learner on its way back.

    Attributes:
        stage: :data:`LEAVING`, :data:`ADDED`, :data:`READY` or :data:`MOVED`.
        role: ``placed``, ``parked`` or ``pending`` (on the depot, not yet admitted).
        state: ``(front x, y m, angle deg, speed m/s)`` the model last gave it (None for
            a pending one).
        type_id: its vType. stay: a pending learner's own stay (s, or None).
        event: the event of its latest loss (``restored`` is set when it is back).
    """

    __slots__ = ("stage", "role", "state", "type_id", "stay", "event")

    def __init__(self, role: str, state, type_id: str, stay, event: dict) -> None:
        self.stage, self.role, self.state = LEAVING, role, state
        self.type_id, self.stay, self.event = type_id, stay, event


class Losses:
    """Every learner SUMO teleported, removed or refused, and the held ones.

    Args:
        api: libsumo or traci (the same API).
        route: the depot's route (re-added learners depart on it at rest, as at first).
    """

    def __init__(self, api, route: str) -> None:
        self.api, self.route = api, route
        self.events: list[dict] = []
        self.held: dict[str, Held] = {}
        self._fresh: list[dict] = []

    def record(self, vid: str, time: float, kind: str, reason: str, restored=False) -> dict:
        """A new event (in :attr:`events`, and in the next :meth:`take`)."""
        event = {"id": vid, "time_s": time, "kind": kind, "reason": reason}
        event["restored"] = restored
        self.events.append(event)
        self._fresh.append(event)
        return event

    def take(self) -> list[dict]:
        """The events since the last call (the coupling tags them with its step)."""
        if not self._fresh:
            return []
        fresh, self._fresh = self._fresh, []
        return fresh

    def lose(self, vid: str, role: str, state, type_id: str, stay, event: dict) -> None:
        """Hold a learner SUMO just teleported or removed (again, if held already)."""
        h = self.held.get(vid)
        if h is None:
            self.held[vid] = Held(role, state, type_id, stay, event)
            return
        h.stage, h.event = LEAVING, event
        if state is not None:
            h.state = state

    def gone(self, vid: str) -> None:
        """SUMO has let a held learner go (arrived): re-add it on the depot."""
        h = self.held[vid]
        self.api.vehicle.add(
            vid, self.route, typeID=h.type_id, departLane="0", departPos="free", departSpeed="0"
        )
        h.stage = ADDED

    def back_on_lane(self, vid: str) -> None:
        """A held learner SUMO put back on a lane itself (its teleport ended)."""
        self.held[vid].stage = READY

    def settle(self) -> None:
        """After a step: the learners moved back before it are SUMO's again."""
        if not self.held:
            return
        for vid in [v for v, h in self.held.items() if h.stage == MOVED]:
            self.held.pop(vid).event["restored"] = True

    def state(self) -> list[dict]:
        """The events so far, for a checkpoint."""
        return [dict(e) for e in self.events]

    def restore(self, events, back=frozenset()) -> None:
        """The events of the run a checkpoint resumes; a learner it held then that is in
        the checkpoint (``back``: put back in SUMO now) is restored."""
        self.events = [dict(e) for e in events or ()]
        for vid, e in {e["id"]: e for e in self.events}.items():
            if vid in back:
                e["restored"] = True


def reason_of(vid: str, collisions, teleported: bool, arrived: bool) -> tuple[str, str, dict]:
    """``(kind, SUMO's reason, extra fields)`` of a learner SUMO took off the road.

    Args:
        collisions: SUMO's collisions of the step, ``(collider, victim, type, lane)``.
        teleported: SUMO listed it among the step's starting teleports.
        arrived: SUMO listed it among the step's arrivals (removed).
    """
    done = "removed"
    if teleported:  # a teleport past the end of its one-edge route removes it at once
        done = "teleported and removed" if arrived else "teleported"
    for collider, victim, kind, lane in collisions:
        if vid in (collider, victim):
            other = victim if collider == vid else collider
            what = "collision" if kind == "collision" else f"{kind} collision"
            role = "collider" if collider == vid else "victim"
            reason = f"{what} with '{other}' on lane '{lane}' ({role}); SUMO {done} it"
            return "collision", reason, {"with": other, "collision_type": kind}
    if teleported:
        reason = "SUMO teleported it without a collision (it waited on a lane longer than "
        return "teleport", reason + "--time-to-teleport)", {}
    if arrived:
        reason = "SUMO removed it without a teleport or a collision (e.g. --time-to-teleport"
        return "removed", reason + ".remove)", {}
    return "vanished", "SUMO no longer knows it", {}


class LossHandling:
    """The :class:`~bridge.sumo.backend.SumoBackend`'s part in keeping every learner: its
    ``_losses`` (:class:`Losses`) and the learners SUMO takes off the road in a step
    (``advance``), held by ``read`` and ``write`` until they are back. Called inside the
    backend's guards (its libsumo errors become a ``SumoError`` there).
    """

    def _prepare_types(self) -> None:
        """Learning vTypes without a speed deviation: a learner re-added on the depot then
        draws no speed factor from the random stream SUMO's own vehicles draw theirs from
        (each learner departs with speedFactor 1 anyway: :data:`bridge.sumo.depot.DEPARTURE`)."""
        for kind in sorted(self.learning_types & set(self.api.vehicletype.getIDList())):
            self.api.vehicletype.setSpeedDeviation(kind, 0.0)

    def _catch_losses(self, arrived, teleported) -> None:
        """After a step: each learner SUMO teleported or removed in it (the bridge's own
        removals are forgotten already: no vType) is recorded and held; a held one SUMO
        has let go is re-added on the depot, one it put back on a lane is moved back."""
        book, gone, tele = self._losses, set(arrived), set(teleported)
        collisions = None
        for vid in dict.fromkeys(chain(teleported, arrived)):
            if self._type.get(vid) not in self.learning_types:
                continue
            h = book.held.get(vid)
            if h is not None and h.stage == LEAVING:  # SUMO lets it go now
                if vid in gone:
                    book.gone(vid)
                continue
            if collisions is None:
                collisions = [
                    (c.collider, c.victim, c.type, c.lane)
                    for c in self.api.simulation.getCollisions()
                ]
            kind, why, extra = reason_of(vid, collisions, vid in tele, vid in gone)
            event = book.record(vid, self._time, kind, why)
            event.update(extra)
            role, state = self._role_of(vid)
            if state is None and role != "pending":
                continue  # nothing to put it back at (never moved): it stays lost
            book.lose(vid, role, state, self._type[vid], self._stay.get(vid), event)
            if role == "pending":
                self._pending = [i for i in self._pending if i != vid]
            if vid in gone:
                book.gone(vid)
        if book.held:
            for vid in self.api.simulation.getEndingTeleportIDList():
                if book.held.get(vid) is not None and book.held[vid].stage == LEAVING:
                    book.back_on_lane(vid)

    def _role_of(self, vid: str) -> tuple[str, tuple | None]:
        """A lost learner's role (placed, parked, pending) and the state the model last
        gave it (SUMO's frame; None for a pending one)."""
        if vid in self._parked:
            return "parked", (*self._parked[vid], 0.0)
        if vid in self._pending:
            return "pending", None
        for ids, cols in reversed(self._sent):  # this step's moves
            if vid in ids:
                k = ids.index(vid)
                return "placed", tuple(c[k] for c in cols)
        h = self._losses.held.get(vid)
        return "placed", None if h is None else h.state

    def _hold_back(self, ids: list[str], front, angle, speed) -> set[str]:
        """The held learners among ``ids`` that this write does not move: each keeps the
        model's new state; one ready (departed on the depot) is moved back instead."""
        skip = set()
        for k, vid in enumerate(ids):
            h = self._losses.held.get(vid)
            if h is None or self._back(vid):
                continue
            h.state = (float(front[k, 0]), float(front[k, 1]), float(angle[k]), float(speed[k]))
            skip.add(vid)
        return skip

    def _back(self, vid: str) -> bool:
        """Whether a held learner is moved back now (departed on the depot, or on a lane
        again), set up as :meth:`place` sets a learner up."""
        h = self._losses.held[vid]
        if h.stage != READY:
            return False
        self.api.vehicle.setSpeedMode(vid, SPEED_MODE_NONE)
        if self.gui:
            self._view.paint(self.api, [vid])
        h.stage = MOVED
        return True

    def _repend(self, vid: str) -> float | None:
        """A lost pending learner departed again: it is pending as before, with its stay."""
        h = self._losses.held.pop(vid)
        h.event["restored"] = True
        return h.stay

    def _remove_learner(self, vid: str) -> None:
        """``vehicle.remove``; a held learner SUMO is still letting go (teleporting) is
        only dropped: removing it then crashes SUMO, and it leaves by itself."""
        h = self._losses.held.pop(vid, None)
        if h is None or h.stage != LEAVING:
            self.api.vehicle.remove(vid)

    def _is_learner(self, vid: str) -> bool:
        """Whether a vehicle (departed or not) is of a learning vType."""
        kind = self._type.get(vid)
        return (kind or self.api.vehicle.getTypeID(vid)) in self.learning_types

    def new_losses(self) -> list[dict]:
        """The learners SUMO teleported, removed or refused since the last call
        (the coupling adds its step to each)."""
        return self._losses.take()

    def _learner_columns(self, ids: list[str]) -> tuple:
        """:meth:`_vehicle_columns` of placed learners; a held one's row is the state the
        model last gave it (:func:`bridge.sumo.reading.with_held`)."""
        held = self._losses.held
        if not held:
            return self._vehicle_columns(ids)
        live = self._vehicle_columns([i for i in ids if i not in held])
        return with_held(ids, live, {i: held[i].state for i in ids if i in held})

    def _others(self) -> tuple:
        """:meth:`_vehicle_columns` of the sensed vehicles and the parked learners.

        One SUMO no longer knows (removed by someone else's call between steps; arrivals
        were dropped in :meth:`advance`) is dropped; one SUMO hides stays registered
        (:func:`~bridge.sumo.reading.shown` leaves it out until it shows again).
        """
        ids = list(chain(self._sensed, self._parked))
        held = self._losses.held
        if held and not held.keys().isdisjoint(self._parked):  # (held: at their place)
            live = self._others_known([i for i in ids if i not in held])
            return with_held(ids, live, {i: held[i].state for i in ids if i in held})
        return self._others_known(ids)

    def _refused(self, waiting: list[str]) -> None:
        """At the end: each learner among the vehicles SUMO has not inserted yet (their
        depart time passed) is recorded (``refused``)."""
        for vid in waiting:
            if vid not in self._losses.held and self._is_learner(vid):
                late = self.api.vehicle.getDepartDelay(vid)
                why = f"SUMO had not inserted it on the depot {late:g} s after its depart"
                self._losses.record(vid, self._time, "refused", why)
