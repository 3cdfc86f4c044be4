"""When each learner enters the standalone world, as SUMO would depart it.

``bridge kinematic --scenario`` replays a scenario's learning vehicles, trips and flows
(:class:`LearnerEntry`, read from its route files by :mod:`bridge.sumo.learners`) with
SUMO's timing: a vehicle departing at ``depart`` s enters at step ``ceil((depart - begin)
/ step-length)``, a flow's vehicles at ``begin + k * period`` (``period``,
``vehsPerHour``/``perHour``, or ``number`` over ``end - begin``) while before ``end`` and
within ``number``. Random flows (``probability``, ``period="exp(..)"``) and departures
SUMO triggers itself are refused: they have no time to replay.

Times are kept in whole milliseconds, as SUMO keeps them (``bridge/sumo/SUMO.md``), so a
departure off the step grid rounds as it does in SUMO.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from bridge.core.errors import ConfigError

MS = 1000  # SUMO keeps time in integer milliseconds


def _ms(seconds: float) -> int:
    """Seconds -> SUMO's integer milliseconds, rounded as SUMO's ``string2time`` does."""
    return math.floor(seconds * MS + 0.5)


@dataclass(frozen=True)
class LearnerEntry:
    """A learning ``<vehicle>``, ``<trip>`` or ``<flow>`` as the route file gives it.

    Attributes:
        id, where, tag: its id, ``"<file>: <tag> '<id>'"``, its tag.
        attrs: its departure attributes (``depart`` or ``begin end number period
            vehsPerHour perHour probability``) as given, ``((name, text), ...)``.
        stay: its own ``bridge.stay`` (s), or None.
    """

    id: str
    where: str
    tag: str
    attrs: tuple[tuple[str, str], ...]
    stay: float | None = None


class Departures:
    """When each learner of a scenario enters the standalone world, as SUMO departs it,
    released step by step (so a checkpoint holds the rules, not a list of every vehicle).

    A vehicle departing at ``depart`` s is inserted by SUMO at the first step at or after
    it (times in whole milliseconds, as SUMO keeps them) and placed one step later, so
    its first step in the trace is ``ceil((depart - begin) / step-length)`` (0: placed with
    the first ones). A flow's ``k``-th vehicle (SUMO's id ``<flow>.<k>``) departs at
    ``begin + k * period`` (``period``; ``3600 / vehsPerHour`` or ``perHour``; ``(end -
    begin) / number`` when only ``number`` and ``end`` are given) while before ``end`` and
    ``k < number``. Within a step, in order of departure time, then of the files.

    Args:
        streams: ``[id, is_flow, first ms, period ms, number or None, end ms or None,
            stay steps or None, vehicles released]`` per vehicle or flow.
        begin_ms, step_ms: the scenario's begin and step length, ms.
    """

    def __init__(self, streams, begin_ms: int, step_ms: int) -> None:
        self.streams = [list(st) for st in streams]
        self.begin_ms, self.step_ms = int(begin_ms), int(step_ms)

    @staticmethod
    def of(
        entries: tuple[LearnerEntry, ...],
        begin: float,
        step_length: float,
        stay: float | None = None,
    ) -> Departures:
        """The departures of a scenario's learners.

        Args:
            entries: every learning vehicle, trip and flow, in file order.
            begin: the scenario's begin, s.
            step_length: SUMO's step length, s.
            stay: the scenario's ``bridge.stay`` (s), for the entries without their own
                (None: they stay until the run ends).

        Raises:
            ConfigError: naming the file, element and attribute of a departure the
                standalone world cannot replay (``triggered``, a random flow, a flow
                without a rate).
        """
        streams = []
        for e in entries:
            s = e.stay if e.stay is not None else stay
            steps = None if s is None else math.ceil((s - 1e-9) / step_length)
            streams.append([e.id, e.tag == "flow", *_stream(e, _ms(begin)), steps, 0])
        return Departures(streams, _ms(begin), _ms(step_length))

    def state(self) -> dict:
        return {"streams": self.streams, "begin_ms": self.begin_ms, "step_ms": self.step_ms}

    @staticmethod
    def from_state(state: dict) -> Departures:
        return Departures(state["streams"], state["begin_ms"], state["step_ms"])

    def due(self, step: int) -> list[tuple[str, int | None]]:
        """``(id, stay steps or None)`` of every learner not yet released whose first step
        is ``step`` or earlier, in order of entry; they count as released."""
        found = []
        for order, st in enumerate(self.streams):
            vid, flow, first, period, number, end, stay, k = st
            while (number is None or k < number) and (end is None or first + k * period < end):
                t = first + k * period
                if max(0, -((self.begin_ms - t) // self.step_ms)) > step:  # ceil, whole ms
                    break
                found.append((t, order, f"{vid}.{k}" if flow else vid, stay))
                k += 1
            st[7] = k
        found.sort()
        return [(vid, stay) for _, _, vid, stay in found]


def _seconds(e: LearnerEntry, name: str, positive: bool = False) -> float:
    """The entry's attribute ``name`` as a finite number of seconds."""
    text = dict(e.attrs)[name]
    try:
        v = float(text)
    except ValueError:
        raise ConfigError(
            f"{e.where}: {name}={text!r} cannot be replayed by bridge kinematic "
            "--scenario (it needs a number of seconds)"
        ) from None
    if not math.isfinite(v) or (positive and v <= 0):
        raise ConfigError(f"{e.where}: {name}={text!r} must be a finite positive number")
    return v


def _stream(e: LearnerEntry, begin_ms: int) -> tuple[int, int, int | None, int | None]:
    """``(first ms, period ms, number or None, end ms or None)`` of a vehicle or flow."""
    a = dict(e.attrs)
    if e.tag != "flow":
        return (_ms(_seconds(e, "depart")) if "depart" in a else begin_ms), 1, 1, None
    if "probability" in a:
        raise ConfigError(
            f"{e.where}: probability={a['probability']!r} (a random flow) cannot "
            "be replayed by bridge kinematic --scenario: give period, "
            "vehsPerHour or number"
        )
    first = _ms(_seconds(e, "begin")) if "begin" in a else begin_ms
    end = _ms(_seconds(e, "end")) if "end" in a else None
    number = None
    if "number" in a:
        try:
            number = int(a["number"])
        except ValueError:
            raise ConfigError(f"{e.where}: number={a['number']!r} is not an integer") from None
    rate = [k for k in ("period", "vehsPerHour", "perHour") if k in a]
    if rate:
        k = rate[0]
        per = _seconds(e, k, True)
        period = _ms(per) if k == "period" else _ms(3600.0 / per)
    elif number is not None and end is not None:
        period = (end - first) // max(number, 1)
    else:
        raise ConfigError(
            f"{e.where}: a flow needs period, vehsPerHour or number and end to be "
            "replayed by bridge kinematic --scenario"
        )
    if period <= 0:
        raise ConfigError(f"{e.where}: its vehicles would all depart at once (period 0)")
    return first, period, number, end
