"""The learners a scenario's route and additional files define.

- a ``<vType>`` with at least one ``<param key="bridge.KEY" value="...">`` is a *learning*
  type (:class:`LearnerType`); every vehicle of it learns, every other vehicle and person
  is only sensed;
- a learning ``<vehicle>``, ``<trip>`` or ``<flow>`` may carry its own ``bridge.stay``
  and layout (:data:`VEHICLE_KEYS`: ``bridge.start``, ``heading``, ``goals``,
  ``on_arrival``; :class:`LearnerLayout`); its departure is a
  :class:`~bridge.sim.departures.LearnerEntry`.

Every function takes the parsed files as ``trees``: ``[(path, root element)]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from bridge.core.errors import ConfigError
from bridge.sim.departures import LearnerEntry
from bridge.sim.layout import ON_ARRIVAL
from bridge.sim.settings import PREFIX, is_key, known
from bridge.sumo.files import (
    PASSENGER_LENGTH_M,
    PASSENGER_WIDTH_M,
    VEHICLE_TAGS,
    float_attr,
    seconds,
    vehicles,
    xy_list,
)


@dataclass(frozen=True)
class LearnerType:
    """A learning ``<vType>``.

    Attributes:
        id: the vType id.
        file: where it is defined.
        max_speed: m/s (defines the unit of length with the step length).
        length, width: m.
        params: ``((key, value text), ...)`` of its ``bridge.*`` params, prefix removed.
    """

    id: str
    file: str
    max_speed: float
    length: float
    width: float
    params: tuple[tuple[str, str], ...]


@dataclass(frozen=True)
class LearnerLayout:
    """One learning vehicle's own placement and route (``bridge.start`` etc.).

    Attributes:
        id: the vehicle (or flow) id. where: ``"<file>: vehicle '<id>'"`` for messages.
        start: ``(x, y)`` model units. heading: ``(x, y)``, not zero.
        goals: ``((x, y), ...)`` model units, at least one.
        on_arrival: one of :data:`bridge.sim.layout.ON_ARRIVAL`.
        flow: the element is a flow (the layout serves each of its vehicles).
    """

    id: str
    where: str
    start: tuple[float, float]
    heading: tuple[float, float]
    goals: tuple[tuple[float, float], ...]
    on_arrival: str = "redraw"
    flow: bool = False


def learning_types(trees) -> list[LearnerType]:
    """Every learning vType of the files, in file order.

    Raises:
        ConfigError: an unknown ``bridge.*`` key, no ``maxSpeed``, a size that is not > 0.
    """
    types = []
    for path, root in trees:
        for el in root.iter("vType"):
            params = tuple(
                (p.get("key", "")[len(PREFIX) :], p.get("value", ""))
                for p in el.iter("param")
                if p.get("key", "").startswith(PREFIX)
            )
            if params:
                types.append(_learning_type(el, path, params))
    return types


def _learning_type(el, path, params) -> LearnerType:
    where = f"{path}: vType '{el.get('id')}'"
    for key, _ in params:
        if not is_key(key):
            raise ConfigError(f"{where}: unknown parameter {PREFIX}{key} (known: {known()})")
    if el.get("maxSpeed") is None:
        raise ConfigError(
            f"{where}: a learning vType needs maxSpeed (it defines the model's units)"
        )
    max_speed = float_attr(el, "maxSpeed", where)
    length = float_attr(el, "length", where, PASSENGER_LENGTH_M)
    width = float_attr(el, "width", where, PASSENGER_WIDTH_M)
    for name, v in (("maxSpeed", max_speed), ("length", length), ("width", width)):
        if v <= 0:
            raise ConfigError(f"{where}: {name} must be > 0, got {v:g}")
    return LearnerType(el.get("id", ""), str(path), max_speed, length, width, params)


def mixed_distributions(trees, learner_types: set[str]) -> dict[str, str]:
    """The vTypeDistributions holding a learning vType: id -> the first such vType's id."""
    mixed = {}
    for _, root in trees:
        for d in root.iter("vTypeDistribution"):
            members = {v.get("id") for v in d.iter("vType")} | set(d.get("vTypes", "").split())
            hit = sorted(members & learner_types)
            if hit:
                mixed[d.get("id")] = hit[0]
    return mixed


def check_distributions(trees, learner_types: set[str]) -> None:
    """A vehicle of a vTypeDistribution holding a learning vType would learn or not by a
    random draw, departing on the road: refused."""
    mixed = mixed_distributions(trees, learner_types)
    if not mixed:
        return
    for path, el in vehicles(trees, set(mixed)):
        dist = el.get("type")
        raise ConfigError(
            f"{path}: {el.tag} '{el.get('id')}' has type '{dist}', a vTypeDistribution holding "
            f"the learning vType '{mixed[dist]}': give learners their learning vType itself"
        )


def count_learners(trees, type_ids: set[str]) -> int:
    """The learning vehicles the route files define: vehicles, trips and the ``number`` of
    flows (flows without ``number`` are not counted)."""
    n = 0
    for _, root in trees:
        for el in root:
            if el.get("type") not in type_ids:
                continue
            if el.tag in ("vehicle", "trip"):
                n += 1
            elif el.tag == "flow" and el.get("number") is not None:
                try:
                    n += int(el.get("number"))
                except ValueError:
                    pass  # SUMO itself reports a bad number when it loads the file
    return n


# -- per-vehicle params ----------------------------------------------------------------


def _seconds(text: str) -> float:
    v = seconds(text)  # plain or clock format, as SUMO reads times
    if not (math.isfinite(v) and v > 0):
        raise ValueError
    return v


def _xy(text: str) -> tuple[float, float]:
    points = xy_list(text)
    if len(points) != 1:
        raise ValueError
    return points[0]


def _heading(text: str) -> tuple[float, float]:
    x, y = _xy(text)
    if x == 0.0 and y == 0.0:
        raise ValueError
    return x, y


def _on_arrival(text: str) -> str:
    if text not in ON_ARRIVAL:
        raise ValueError
    return text


#: ``bridge.*`` params a learning vehicle or flow may carry itself: key -> (parse, what it
#: needs). The layout keys (model units, the driving polygon's frame) give the learner's
#: first placement and route (:mod:`bridge.sim.layout`); the parsers raise ValueError on
#: bad text.
VEHICLE_KEYS = {
    "stay": (_seconds, "a number of seconds > 0"),
    "start": (_xy, "one point x,y (model units)"),
    "heading": (_heading, "a non-zero direction x,y"),
    "goals": (xy_list, "one or more points x,y separated by spaces (model units)"),
    "on_arrival": (_on_arrival, "one of " + ", ".join(ON_ARRIVAL)),
}
LAYOUT_KEYS = ("start", "heading", "goals", "on_arrival")
#: a flow's departure attributes (a vehicle's: ``depart``)
FLOW_ATTRS = ("begin", "end", "number", "period", "vehsPerHour", "perHour", "probability")
#: the departure attributes that are SUMO times (plain seconds or clock format)
TIME_ATTRS = ("depart", "begin", "end", "period")


def _plain_time(name: str, text: str) -> str:
    """A departure attribute as the standalone world reads it: a clock-format time
    (``"0:01:30"``) in plain seconds; anything else unchanged (SUMO reports it)."""
    if name not in TIME_ATTRS or ":" not in text:
        return text
    try:
        return repr(seconds(text))
    except ValueError:
        return text


def vehicle_params(trees, learner_types: set[str]):
    """Per-vehicle and per-flow ``bridge.*`` params: known keys, valid values, and only on
    learners (SUMO loads a flow's vehicles as they depart, so a bad value would otherwise
    surface mid-run).

    Returns:
        ``(layouts, entries)``: the learners' own layouts (``bridge.start`` ...), in file
        order, empty when no learner has one (either every learner gives start, heading
        and goals, or none); every learner's :class:`~bridge.sim.departures.LearnerEntry`.

    Raises:
        ConfigError: naming the file, element and param of a bad one, or a learner
            without a layout beside one with.
    """
    layouts, plain, entries = [], [], []
    for path, root in trees:
        for el in root:
            if el.tag not in VEHICLE_TAGS:
                continue
            where = f"{path}: {el.tag} '{el.get('id')}'"
            values = _params_of(el, where, learner_types)
            if el.get("type") not in learner_types:
                continue
            names = FLOW_ATTRS if el.tag == "flow" else ("depart",)
            attrs = tuple((a, _plain_time(a, el.get(a))) for a in names if el.get(a) is not None)
            entries.append(LearnerEntry(el.get("id", ""), where, el.tag, attrs, values.get("stay")))
            lay = _layout(el, where, values)
            if lay is None:
                plain.append(where)
            else:
                layouts.append(lay)
    if layouts and plain:
        raise ConfigError(
            f"{plain[0]}: has no {PREFIX}start while {layouts[0].where} has one: give "
            "every learner its layout or none (the others are placed at random)"
        )
    return tuple(layouts), tuple(entries)


def _params_of(el, where: str, learner_types: set[str]) -> dict:
    """An element's own ``bridge.*`` params, parsed: key (prefix removed) -> value."""
    values = {}
    for p in el.iter("param"):
        key = p.get("key", "")
        if not key.startswith(PREFIX):
            continue
        name, text = key[len(PREFIX) :], p.get("value", "")
        if el.get("type") not in learner_types:
            raise ConfigError(
                f"{where}: {key} on a vehicle that does not learn (its "
                f"type {el.get('type')!r} is not a learning vType)"
            )
        if name not in VEHICLE_KEYS:
            raise ConfigError(
                f"{where}: unknown per-vehicle parameter {key} (known: "
                + ", ".join(PREFIX + k for k in VEHICLE_KEYS)
                + ")"
            )
        parse, needs = VEHICLE_KEYS[name]
        try:
            values[name] = parse(text.strip())
        except ValueError:
            raise ConfigError(f"{where}: {key}={text!r} must be {needs}") from None
    return values


def _layout(el, where: str, values: dict) -> LearnerLayout | None:
    """A learner's layout from its params, or None when it gives none."""
    given = [k for k in LAYOUT_KEYS if k in values]
    if not given:
        return None
    for k in ("start", "heading", "goals"):
        if k not in values:
            raise ConfigError(
                f"{where}: {PREFIX}{given[0]} needs {PREFIX}{k} too "
                f"(a learner's layout is {PREFIX}start, heading, goals and "
                "optionally on_arrival)"
            )
    return LearnerLayout(
        el.get("id", ""),
        where,
        values["start"],
        values["heading"],
        values["goals"],
        values.get("on_arrival", "redraw"),
        el.tag == "flow",
    )
