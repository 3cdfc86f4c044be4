"""A SUMO scenario (``.sumocfg`` + net, route and additional files) -> the run's config.

Pure parsing with ``xml.etree`` (no libsumo): every bad input is found here, before
SUMO starts or an output is created, and reported as a :class:`ConfigError` naming the
file or the key.

Conventions (all SUMO-native, so ``sumo-gui -c`` opens the same files):

- the driving polygon is a ``<poly type="bridge.driving" shape="x,y x,y ...">`` in an
  additional file (metres, net coordinates);
- a ``<vType>`` with at least one ``<param key="bridge.KEY" value="...">`` is a *learning*
  type; every vehicle of it learns, every other vehicle and person is only sensed;
- the learning type's ``maxSpeed`` x ``step-length`` is one model length unit
  (:meth:`bridge.core.units.Scale.sumo`); every ``bridge.*`` value is in model units;
- the seed is the sumocfg's ``<seed>`` unless ``--seed`` is given;
- ``<param key="bridge.preset" value="NAME"/>`` on the learning vType replaces the random
  first spawn by the encounter preset NAME of :mod:`bridge.sim.presets` (same positions,
  headings, destinations and networks as ``bridge kinematic --preset NAME``);
- per learning ``<vehicle>``, ``<trip>`` or ``<flow>``, its own layout
  (:class:`LearnerLayout`, a row of a keyed :class:`~bridge.sim.layout.Layout`):
  ``bridge.start`` ``"x,y"``, ``bridge.heading`` ``"x,y"`` (any non-zero length),
  ``bridge.goals`` ``"x,y x,y ..."`` (model units, the polygon's frame divided by the
  unit) and optionally ``bridge.on_arrival`` (``redraw`` the default, ``next``, ``stop``,
  ``leave``). Every learner has one or none does; starts and goals lie in the driving
  polygon. Each applies when its vehicle departs (every vehicle of a flow gets the
  flow's); a learner whose start is taken waits on the depot until it is free;
- ``bridge.stay`` per vehicle or flow: seconds before the learner leaves.

The standalone world (``bridge kinematic --scenario``) replays the learners' departures
(:class:`Departures`): a vehicle departing at ``depart`` s enters at step
``ceil((depart - begin) / step-length)`` as in SUMO, a flow's vehicles at ``begin + k *
period`` (``period``, ``vehsPerHour``/``perHour``, or ``number`` over ``end - begin``)
while before ``end`` and within ``number``; random flows (``probability``, ``period="exp(..)"``)
are refused there.
"""

from __future__ import annotations

import dataclasses
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bridge.core.config import ModelConfig, OutputConfig, PolicyConfig, RunConfig, WorldConfig
from bridge.core.errors import ConfigError
from bridge.core.units import (
    PASSING_DISTANCE_FACTOR,
    Scale,
    lambda_from_paper,
    passing_distance,
)
from bridge.core.world import Polygon
from bridge.sim.layout import ON_ARRIVAL, Layout
from bridge.sim.settings import KEYS, PREFIX, convert, is_key, known, parse_sets

DRIVING_POLY_TYPE = "bridge.driving"
DEFAULT_STEPS = 10000
# SUMO's passenger-car defaults, used where a learning vType leaves them out.
DEFAULT_LENGTH_M = 5.0
DEFAULT_WIDTH_M = 1.8


# lambda_units: "model" (lambda1, lambda2 as given) or "paper" (given for the paper's
# 260-unit car, rescaled by this scenario's car length, x k^3)
LAMBDA_UNITS = ("model", "paper")


def _policy_key(key: str) -> bool:
    """Keys that may differ between learning types (each type its own policy)."""
    return key == "policy" or key not in KEYS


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
class Scenario:
    """What the bridge needs to know of a SUMO scenario before starting SUMO.

    Attributes:
        config_file: the ``.sumocfg``.
        net_file, route_files, additional_files: resolved paths.
        step_length: s. begin, end: s (end None when not set).
        seed: the sumocfg's seed, or None.
        polygon_m: driving polygon vertices in metres ``((x, y), ...)``.
        polygon_source: ``"<file>: poly '<id>'"`` for messages.
        learner: the learning type (several must agree; the first is kept).
        learner_type_ids: every learning vType id.
        n_learners: learning vehicles the route files define (vehicles, trips and the
            ``number`` of flows; flows without ``number`` are not counted).
        net_location: the net's ``<location>`` attributes ``((name, value), ...)``.
        net_boundary: its ``convBoundary`` (xmin, ymin, xmax, ymax), m.
        net_edges: its (non-internal) edge ids.
        learners: every learning type.
        layouts: the learners' own layouts (``bridge.start``, ``heading``, ``goals``,
            ``on_arrival`` per vehicle or flow), in file order; empty: random first spawns.
        entries: every learning vehicle, trip and flow (departure and stay), in file order.
    """

    config_file: Path
    net_file: Path
    route_files: tuple[Path, ...]
    additional_files: tuple[Path, ...]
    step_length: float
    begin: float
    end: float | None
    seed: int | None
    polygon_m: tuple[tuple[float, float], ...]
    polygon_source: str
    learner: LearnerType
    learner_type_ids: tuple[str, ...]
    n_learners: int
    net_location: tuple[tuple[str, str], ...] = ()
    net_boundary: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    net_edges: frozenset[str] = frozenset()
    learners: tuple[LearnerType, ...] = ()
    layouts: tuple[LearnerLayout, ...] = ()
    entries: tuple[LearnerEntry, ...] = ()

    @property
    def scale(self) -> Scale:
        """Model units in SI, for model time step ``eps = 1`` (see :meth:`scale_for`)."""
        return Scale.sumo(self.learner.max_speed, self.step_length)

    def scale_for(self, eps: float) -> Scale:
        return Scale.sumo(self.learner.max_speed, self.step_length, eps)


@dataclass(frozen=True)
class SumoRun:
    """A parsed scenario with its resolved run configuration.

    Attributes:
        scenario: the scenario.
        config: model and world in model units, outputs, steps, seed.
        scale: model units in SI.
        stay: seconds a learner stays after its spawn before it leaves (None: forever).
        initial: the preset's :class:`~bridge.sim.coupling.InitialPlacement` (``bridge.preset``),
            for ``Coupling(initial=...)``; None: the random spawn.
        preset: what the summary records about the preset (``{"name": ..., ...}``) or None.
        lambdas: how lambda1, lambda2 were obtained (``{"units": "paper", "factor": k^3,
            "given": [l1, l2]}``), for the summary; None: as given, in model units.
        warnings: one line each, for the user (e.g. a passing distance far from the car).
        policy_of_type: each learning vType's policy (``bridge.policy``).
    """

    scenario: Scenario
    config: RunConfig
    scale: Scale
    stay: float | None
    initial: object = None
    preset: dict | None = None
    lambdas: dict | None = None
    warnings: tuple[str, ...] = ()
    policy_of_type: dict | None = None

    def assign(self, type_of):
        """``Coupling(assign=...)`` from ``type_of(ids) -> vType ids``, or None when one
        policy drives every learner."""
        of = self.policy_of_type or {}
        if len(set(of.values())) <= 1:
            return None
        return lambda ids: [of[t] for t in type_of(ids)]


# -- XML helpers -----------------------------------------------------------------------


def _parse_xml(path: Path, what: str) -> ET.Element:
    if not path.exists():
        raise ConfigError(f"{what} {path} does not exist")
    if not path.is_file():
        raise ConfigError(f"{what} {path} is not a file")
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as e:
        raise ConfigError(f"{what} {path} is malformed XML: {e}") from None
    except OSError as e:
        raise ConfigError(f"cannot read {what} {path}: {e.strerror}") from None


def _float_attr(el: ET.Element, name: str, where: str, default: float | None = None) -> float:
    text = el.get(name)
    if text is None:
        if default is None:
            raise ConfigError(f"{where}: missing attribute {name}")
        return default
    try:
        v = float(text)
    except ValueError:
        raise ConfigError(f"{where}: {name}={text!r} is not a number") from None
    if not math.isfinite(v):
        raise ConfigError(f"{where}: {name}={text!r} is not finite")
    return v


def _config_values(root: ET.Element) -> dict[str, str]:
    """Option name -> value of a sumocfg (sections or flat; short aliases mapped)."""
    aliases = {"n": "net-file", "r": "route-files", "a": "additional-files"}
    values = {}
    for el in root.iter():
        if el is root or "value" not in el.attrib:
            continue
        values[aliases.get(el.tag, el.tag)] = el.get("value")
    return values


def _file_list(text: str | None, base: Path) -> tuple[Path, ...]:
    if not text:
        return ()
    names = [s for part in text.split(",") for s in part.split()]
    return tuple((base / n) if not Path(n).is_absolute() else Path(n) for n in names)


def _parse_shape(text: str, where: str) -> tuple[tuple[float, float], ...]:
    points = []
    for token in text.split():
        parts = token.split(",")
        try:
            if len(parts) not in (2, 3):
                raise ValueError
            x, y = float(parts[0]), float(parts[1])
        except ValueError:
            raise ConfigError(f"{where}: bad shape point {token!r}") from None
        points.append((x, y))
    return tuple(points)


# -- the scenario ----------------------------------------------------------------------


def load_scenario(path: str | Path) -> Scenario:
    """Parse and validate a ``.sumocfg`` and the files it names.

    Raises:
        ConfigError: naming the file (and element or key) of any bad input.
    """
    cfg = Path(path)
    root = _parse_xml(cfg, "sumocfg")
    if root.tag not in ("configuration", "sumoConfiguration"):
        raise ConfigError(f"sumocfg {cfg}: root element is <{root.tag}>, not <configuration>")
    values = _config_values(root)
    base = cfg.parent
    nets = _file_list(values.get("net-file"), base)
    if len(nets) != 1:
        raise ConfigError(f"sumocfg {cfg}: needs exactly one net-file")
    net_root = _parse_xml(nets[0], "net-file")
    if net_root.tag != "net":
        raise ConfigError(f"net-file {nets[0]}: root element is <{net_root.tag}>, not <net>")
    location, boundary = _net_location(net_root, nets[0])
    routes = _file_list(values.get("route-files"), base)
    additionals = _file_list(values.get("additional-files"), base)
    trees = [(p, _parse_xml(p, "route-file")) for p in routes]
    for path, root in trees:
        _check_sorted(path, root)
    trees += [(p, _parse_xml(p, "additional-file")) for p in additionals]

    step_length = _number(values, "step-length", cfg, 1.0, positive=True)
    begin = _number(values, "begin", cfg, 0.0)
    end = _number(values, "end", cfg, None) if "end" in values else None
    seed = None
    if "seed" in values:
        try:
            seed = int(values["seed"])
        except ValueError:
            raise ConfigError(f"sumocfg {cfg}: seed {values['seed']!r} is not an integer") from None
        if seed < 0:
            raise ConfigError(f"sumocfg {cfg}: seed must be >= 0, got {seed}")

    polygon, source = _driving_polygon(trees, cfg)
    _check_inside(polygon, source, boundary, nets[0])
    types = _learning_types(trees)
    if not types:
        raise ConfigError(
            f"sumocfg {cfg}: no learning vehicle type (a <vType> with a "
            f'<param key="{PREFIX}..."> in its route or additional files)'
        )
    first = types[0]

    def model_params(t):
        return {k: v for k, v in t.params if not _policy_key(k)}

    for other in types[1:]:
        if other.max_speed != first.max_speed or model_params(other) != model_params(first):
            raise ConfigError(
                f"{other.file}: learning vType '{other.id}' differs from '{first.id}' in "
                "maxSpeed or bridge.* params other than the policy's (one model per run)"
            )
    ids = tuple(t.id for t in types)
    _check_distributions(trees, set(ids))
    for t in types:
        if not any(_vehicles(trees, {t.id})):
            raise ConfigError(
                f"{t.file}: learning vType '{t.id}' has no vehicles (no <vehicle>, <trip> or "
                f'<flow> with type="{t.id}" in the route files)'
            )
    layouts, entries = _check_vehicle_params(trees, set(ids))
    return Scenario(
        config_file=cfg,
        net_file=nets[0],
        route_files=routes,
        additional_files=additionals,
        step_length=step_length,
        begin=begin,
        end=end,
        seed=seed,
        polygon_m=polygon,
        polygon_source=source,
        learner=first,
        learner_type_ids=ids,
        n_learners=_count_learners(trees, set(ids)),
        net_location=tuple(location.items()),
        net_boundary=boundary,
        net_edges=frozenset(
            e.get("id", "") for e in net_root.iter("edge") if e.get("function") != "internal"
        ),
        learners=tuple(types),
        layouts=layouts,
        entries=entries,
    )


def _number(values: dict, key: str, cfg: Path, default, positive: bool = False) -> float:
    if key not in values:
        return default
    try:
        v = float(values[key])
    except ValueError:
        raise ConfigError(f"sumocfg {cfg}: {key} {values[key]!r} is not a number") from None
    if not math.isfinite(v) or (positive and v <= 0):
        raise ConfigError(f"sumocfg {cfg}: {key} must be a finite positive number")
    return v


def _driving_polygon(trees, cfg: Path) -> tuple[tuple[tuple[float, float], ...], str]:
    found = [
        (path, el)
        for path, root in trees
        for el in root.iter("poly")
        if el.get("type") == DRIVING_POLY_TYPE
    ]
    if not found:
        raise ConfigError(
            f'sumocfg {cfg}: no driving polygon (a <poly type="{DRIVING_POLY_TYPE}"> in an '
            "additional file)"
        )
    if len(found) > 1:
        (p1, e1), (p2, e2) = found[:2]
        raise ConfigError(
            f"{p2}: a second driving polygon '{e2.get('id')}' (the first is '{e1.get('id')}' "
            f"in {p1})"
        )
    path, el = found[0]
    where = f"{path}: poly '{el.get('id')}'"
    if el.get("geo", "false").lower() in ("1", "true", "yes", "on"):
        raise ConfigError(f"{where}: geo shapes are not supported; give net coordinates")
    points = _parse_shape(el.get("shape", ""), where)
    _check_simple(points, where)
    Polygon.from_points(points, what=where)  # < 3 points, non-finite, zero area
    return points, where


def _check_simple(points, where: str) -> None:
    """Refuse a polygon whose boundary crosses itself or that encloses no area (naming
    which), before anything draws spawns in it. A bow-tie is self-intersecting even when
    its signed area is zero."""
    import shapely  # only here: the scenario check is its one user

    pts = list(points)
    if len(pts) > 1 and pts[0] == pts[-1]:
        pts = pts[:-1]  # SUMO shapes may repeat the first point to close the ring
    distinct = list(dict.fromkeys(pts))
    if not all(math.isfinite(c) for p in pts for c in p):
        raise ConfigError(f"{where} has non-finite coordinates")
    if len(distinct) < 3:
        raise ConfigError(f"{where} is degenerate: {len(distinct)} distinct points (needs 3)")
    d = np.array(distinct[1:]) - np.array(distinct[0])
    cross = d[:, None, 0] * d[None, :, 1] - d[:, None, 1] * d[None, :, 0]
    if np.abs(cross).max() <= 1e-12 * float(np.abs(d).max()) ** 2:
        raise ConfigError(f"{where} is degenerate: its points lie on one line (zero area)")
    if not shapely.LinearRing(pts).is_simple:
        pair = _first_crossing(pts)
        at = f" (edges {pair[0]} and {pair[1]} cross)" if pair else ""
        raise ConfigError(f"{where} is self-intersecting{at}: give a simple polygon")


def _first_crossing(pts) -> tuple[int, int] | None:
    """The first two edges (1-based, edge k from point k to k+1) that touch other than at
    their shared vertex, or None."""
    import shapely

    n = len(pts)
    edges = [shapely.LineString([pts[k], pts[(k + 1) % n]]) for k in range(n)]
    for i in range(n):
        for j in range(i + 1, n):
            adjacent = j == i + 1 or (i == 0 and j == n - 1)
            meet = edges[i].intersection(edges[j])
            if meet.is_empty:
                continue
            if adjacent and meet.geom_type == "Point":
                continue  # the shared vertex
            return i + 1, j + 1
    return None


def _net_location(net_root: ET.Element, net: Path):
    """The net's ``<location>`` attributes and its convBoundary (m)."""
    loc = net_root.find("location")
    if loc is None or loc.get("convBoundary") is None:
        raise ConfigError(f"net-file {net}: no <location convBoundary=...> (not a SUMO net?)")
    try:
        boundary = tuple(float(v) for v in loc.get("convBoundary").split(","))
    except ValueError:
        boundary = ()
    if len(boundary) != 4 or not all(map(math.isfinite, boundary)):
        raise ConfigError(f"net-file {net}: bad convBoundary {loc.get('convBoundary')!r}")
    return dict(loc.attrib), boundary


def _check_inside(points, where: str, boundary, net: Path) -> None:
    """The driving polygon must lie within the net's boundary: a polygon drawn in other
    coordinates (netconvert shifts a net unless offset.disable-normalization) would
    otherwise run without a word, far from every road."""
    x0, y0, x1, y1 = boundary
    tol = 1e-6 * max(1.0, x1 - x0, y1 - y0)
    for k, (x, y) in enumerate(points):
        if not (x0 - tol <= x <= x1 + tol and y0 - tol <= y <= y1 + tol):
            raise ConfigError(
                f"{where}: point {k + 1} ({x:g}, {y:g}) lies outside the net's boundary "
                f"({x0:g}, {y0:g}) - ({x1:g}, {y1:g}) of {net}; give net coordinates"
            )


def _learning_types(trees) -> list[LearnerType]:
    types = []
    for path, root in trees:
        for el in root.iter("vType"):
            params = tuple(
                (p.get("key", "")[len(PREFIX) :], p.get("value", ""))
                for p in el.iter("param")
                if p.get("key", "").startswith(PREFIX)
            )
            if not params:
                continue
            where = f"{path}: vType '{el.get('id')}'"
            for key, _ in params:
                if not is_key(key):
                    raise ConfigError(
                        f"{where}: unknown parameter {PREFIX}{key} "
                        f"(known: {known()})"
                        "of bridge kinematic --help)"
                    )
            if el.get("maxSpeed") is None:
                raise ConfigError(
                    f"{where}: a learning vType needs maxSpeed (it defines the model's units)"
                )
            max_speed = _float_attr(el, "maxSpeed", where)
            length = _float_attr(el, "length", where, DEFAULT_LENGTH_M)
            width = _float_attr(el, "width", where, DEFAULT_WIDTH_M)
            for name, v in (("maxSpeed", max_speed), ("length", length), ("width", width)):
                if v <= 0:
                    raise ConfigError(f"{where}: {name} must be > 0, got {v:g}")
            types.append(LearnerType(el.get("id", ""), str(path), max_speed, length, width, params))
    return types


ROUTE_TAGS = ("vehicle", "trip", "flow", "person", "personFlow", "container", "containerFlow")
VEHICLE_TAGS = ("vehicle", "trip", "flow")


def _seconds(text: str) -> float:
    v = float(text)
    if not (math.isfinite(v) and v > 0):
        raise ValueError
    return v


def _xy_list(text: str) -> tuple[tuple[float, float], ...]:
    """SUMO shape syntax ``"x,y x,y ..."`` -> finite points (at least one)."""
    points = []
    for token in text.split():
        x, y = (float(c) for c in token.split(","))  # ValueError unless exactly two
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError
        points.append((x, y))
    if not points:
        raise ValueError
    return tuple(points)


def _xy(text: str) -> tuple[float, float]:
    points = _xy_list(text)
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


# bridge.* params a learning vehicle or flow may carry itself: key -> (parse, what it
# needs). The layout keys (model units, the driving polygon's frame) give the learner's
# first placement and route (bridge.sim.layout); the parsers raise ValueError on bad text.
VEHICLE_KEYS = {
    "stay": (_seconds, "a number of seconds > 0"),
    "start": (_xy, "one point x,y (model units)"),
    "heading": (_heading, "a non-zero direction x,y"),
    "goals": (_xy_list, "one or more points x,y separated by spaces (model units)"),
    "on_arrival": (_on_arrival, "one of " + ", ".join(ON_ARRIVAL)),
}
LAYOUT_KEYS = ("start", "heading", "goals", "on_arrival")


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


FLOW_ATTRS = ("begin", "end", "number", "period", "vehsPerHour", "perHour", "probability")


def _departure(el: ET.Element) -> float | None:
    """An entry's departure time (s), or None for one SUMO does not sort ('triggered')."""
    flow = el.tag in ("flow", "personFlow", "containerFlow")
    text = el.get("begin", "0") if flow else el.get("depart")
    try:
        return float(text)
    except (TypeError, ValueError):
        return None


def _check_sorted(path: Path, root: ET.Element) -> None:
    """SUMO silently drops the entries of a route file that depart before one above them."""
    last, last_el = -math.inf, None
    for el in root:
        if el.tag not in ROUTE_TAGS:
            continue
        t = _departure(el)
        if t is None:
            continue
        if t < last:
            raise ConfigError(
                f"route-file {path}: not sorted by departure: {el.tag} '{el.get('id')}' "
                f"(depart {t:g} s) follows {last_el.tag} '{last_el.get('id')}' (depart "
                f"{last:g} s); SUMO would silently drop it: sort the file by depart"
            )
        last, last_el = t, el


def _vehicles(trees, type_ids: set[str]):
    """``(path, element)`` of every vehicle, trip and flow of the given types."""
    for path, root in trees:
        for el in root:
            if el.tag in VEHICLE_TAGS and el.get("type") in type_ids:
                yield path, el


def _check_distributions(trees, learner_types: set[str]) -> None:
    """A vehicle of a vTypeDistribution holding a learning vType would learn or not by a
    random draw, departing on the road: refused."""
    mixed = {}
    for _, root in trees:
        for d in root.iter("vTypeDistribution"):
            members = {v.get("id") for v in d.iter("vType")} | set(d.get("vTypes", "").split())
            hit = sorted(members & learner_types)
            if hit:
                mixed[d.get("id")] = hit[0]
    if not mixed:
        return
    for path, el in _vehicles(trees, set(mixed)):
        dist = el.get("type")
        raise ConfigError(
            f"{path}: {el.tag} '{el.get('id')}' has type '{dist}', a vTypeDistribution holding "
            f"the learning vType '{mixed[dist]}': give learners their learning vType itself"
        )


def _check_vehicle_params(trees, learner_types: set[str]):
    """Per-vehicle and per-flow ``bridge.*`` params: known keys, valid values, and only on
    learners (SUMO loads a flow's vehicles as they depart, so a bad value would otherwise
    surface mid-run).

    Returns:
        ``(layouts, entries)``: the learners' own layouts (``bridge.start`` ...), in file
        order, empty when no learner has one (either every learner gives start, heading
        and goals, or none); every learner's :class:`LearnerEntry`.
    """
    layouts, plain, entries = [], [], []
    for path, root in trees:
        for el in root:
            if el.tag not in VEHICLE_TAGS:
                continue
            where = f"{path}: {el.tag} '{el.get('id')}'"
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
            if el.get("type") not in learner_types:
                continue
            names = FLOW_ATTRS if el.tag == "flow" else ("depart",)
            entries.append(
                LearnerEntry(
                    el.get("id", ""),
                    where,
                    el.tag,
                    tuple((a, el.get(a)) for a in names if el.get(a) is not None),
                    values.get("stay"),
                )
            )
            given = [k for k in LAYOUT_KEYS if k in values]
            if not given:
                plain.append(where)
                continue
            for k in ("start", "heading", "goals"):
                if k not in values:
                    raise ConfigError(
                        f"{where}: {PREFIX}{given[0]} needs {PREFIX}{k} too "
                        f"(a learner's layout is {PREFIX}start, heading, goals and "
                        "optionally on_arrival)"
                    )
            layouts.append(
                LearnerLayout(
                    el.get("id", ""),
                    where,
                    values["start"],
                    values["heading"],
                    values["goals"],
                    values.get("on_arrival", "redraw"),
                    el.tag == "flow",
                )
            )
    if layouts and plain:
        raise ConfigError(
            f"{plain[0]}: has no {PREFIX}start while {layouts[0].where} has one: give "
            "every learner its layout or none (the others are placed at random)"
        )
    return tuple(layouts), tuple(entries)


def _count_learners(trees, type_ids: set[str]) -> int:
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


# -- the run configuration -------------------------------------------------------------


def resolve(
    scenario: Scenario,
    overrides: list[str] = (),
    seed: int | None = None,
    steps: int | None = None,
    output: OutputConfig | None = None,
) -> SumoRun:
    """The run configuration: vType params, then ``--set`` overrides, then the defaults.

    Args:
        scenario: from :func:`load_scenario`.
        overrides: ``key=value`` strings (``--set``).
        seed: ``--seed`` (default: the sumocfg's seed, else 0).
        steps: ``--steps`` (default: (end - begin) / step-length, else 10000).
        output: output settings.
    """
    lt = scenario.learner
    origin_of = {k: f"{lt.file}: vType '{lt.id}' param {PREFIX}{k}" for k, _ in lt.params}
    items = [(k, v, origin_of[k]) for k, v in lt.params] + parse_sets(list(overrides))
    chosen: dict[str, tuple[object, str]] = {}
    for key, text, origin in items:
        chosen[key] = (convert(key, text, origin), origin)

    model_kw = {k: v for k, (v, _) in chosen.items() if KEYS.get(k, ("",))[0] == "model"}
    for key, (value, origin) in chosen.items():  # one at a time, so the message names it
        if KEYS.get(key, ("",))[0] == "model":
            _check(lambda k=key, v=value: ModelConfig(**{k: v}), origin)
    model = _check(lambda: ModelConfig(**model_kw), "model parameters")
    if "variant" in chosen:
        # a named option set (bridge.core.variants) over the vType's values; --set values of
        # the same options must agree with it
        from bridge.core.variants import get_variant

        name, origin = chosen["variant"]
        given = {
            k: v
            for k, (v, o) in chosen.items()
            if o.startswith("--set") and KEYS.get(k, ("",))[0] == "model"
        }
        model = _check(lambda: get_variant(name).apply(model, given), origin)
    scale = scenario.scale_for(model.eps)

    length = lt.length / scale.metres
    width = lt.width / scale.metres
    units, units_origin = chosen.get("lambda_units", ("model", ""))
    if units not in LAMBDA_UNITS:
        raise ConfigError(f"{units_origin}: {units!r} is not one of {', '.join(LAMBDA_UNITS)}")
    lambdas = None
    if units == "paper":
        given = [model.lambda1, model.lambda2]
        model = dataclasses.replace(
            model,
            lambda1=lambda_from_paper(model.lambda1, length),
            lambda2=lambda_from_paper(model.lambda2, length),
        )
        lambdas = {"units": "paper", "factor": lambda_from_paper(1.0, length), "given": given}
    notes, hint = [], ""
    if units != "paper":
        hint = (
            "; for the paper's lambda in this scenario's units use --set lambda_units=paper "
            f"(x (car length / 260)^3 = {lambda_from_paper(1.0, length):.3g})"
        )
    for name in ("lambda1", "lambda2"):
        d = passing_distance(getattr(model, name))
        if d > 0 and not length / PASSING_DISTANCE_FACTOR <= d <= length * PASSING_DISTANCE_FACTOR:
            notes.append(
                f"{name} = {getattr(model, name):.3g} gives a passing distance {name}^(1/3) = "
                f"{d:.3g} units against a car {length:.3g} units long (more than "
                f"{PASSING_DISTANCE_FACTOR:g}x off)" + hint
            )
    world_kw = {k: v for k, (v, _) in chosen.items() if KEYS.get(k, ("",))[0] == "world"}
    world_kw.setdefault("arrival_radius", 0.5 * length)  # MODEL.md: half a car length
    polygon = tuple((x / scale.metres, y / scale.metres) for x, y in scenario.polygon_m)
    base = dict(n=max(1, scenario.n_learners), polygon=polygon, car_length=length, car_width=width)
    for key, value in world_kw.items():
        origin = chosen[key][1] if key in chosen else f"default {key}"
        _check(lambda k=key, v=value: WorldConfig(**{**base, k: v}), origin)
    world = _check(lambda: WorldConfig(**base, **world_kw), "world parameters")

    stay = chosen.get("stay", (None, ""))[0]
    if stay is not None and stay <= 0:
        raise ConfigError(f"{chosen['stay'][1]}: must be > 0 seconds, got {stay:g}")

    if seed is None:
        seed = scenario.seed if scenario.seed is not None else 0
    if steps is None:
        steps = DEFAULT_STEPS
        if scenario.end is not None:
            steps = max(0, int(round((scenario.end - scenario.begin) / scenario.step_length)))
    policy, policy_of_type = _policies(scenario, overrides)
    config = _check(
        lambda: RunConfig(
            model, world, output or OutputConfig(), steps=steps, seed=seed, policy=policy
        ),
        "run",
    )
    initial, preset = None, None
    if "preset" in chosen:
        if scenario.layouts:
            raise ConfigError(
                f"{scenario.layouts[0].where}: {PREFIX}start and "
                f"{chosen['preset'][1]} exclude each other"
            )
        initial, preset = _preset(scenario, config, *chosen["preset"])
    elif scenario.layouts:
        initial = scenario_layout(scenario, config)
    return SumoRun(
        scenario,
        config,
        scale,
        stay,
        initial,
        preset,
        lambdas=lambdas,
        warnings=tuple(notes),
        policy_of_type=policy_of_type,
    )


def _policies(scenario: Scenario, overrides) -> tuple[PolicyConfig, dict[str, str]]:
    """The run's policy section and each learning vType's policy: ``bridge.policy`` per
    vType (default ``learned``), ``--set policy=NAME`` for every type; policy parameters
    from every type and ``--set``, which must agree where two types give one."""
    from bridge.policies.registry import get_spec

    over = {k: (v, o) for k, v, o in parse_sets(list(overrides))}
    of_type, params = {}, {}
    for t in scenario.learners:
        origin = f"{t.file}: vType '{t.id}'"
        given = dict(t.params)
        name = over["policy"][0] if "policy" in over else given.get("policy", "learned")
        get_spec(name, over["policy"][1] if "policy" in over else f"{origin} param {PREFIX}policy")
        of_type[t.id] = name
        for key, text in t.params:
            if not _policy_key(key) or key == "policy":
                continue
            where = f"{origin} param {PREFIX}{key}"
            value = convert(key, text, where)
            if key in params and params[key][0] != value:
                raise ConfigError(
                    f"{where}: {value!r} differs from {params[key][1]} "
                    f"({params[key][0]!r}): one value per run"
                )
            params[key] = (value, where)
    for key, (text, origin) in over.items():
        if _policy_key(key) and key != "policy":
            params[key] = (convert(key, text, origin), origin)
    default = of_type[scenario.learner.id]
    typed = tuple(sorted((k, v) for k, (v, _) in params.items()))
    return PolicyConfig(default, typed), of_type


def _preset(scenario: Scenario, config: RunConfig, name: str, origin: str):
    """``bridge.preset``: the preset's initial placement, built by :mod:`bridge.sim.presets`
    from the resolved model and seed; its cars must match the scenario's learners and lie
    in its driving polygon (model units)."""
    from bridge.sim.presets import get_preset  # (only a preset scenario needs them)

    p = _check(lambda: get_preset(name), origin)
    if scenario.n_learners != p.n:
        raise ConfigError(
            f"{origin}: preset {name!r} has {p.n} cars, the route files define "
            f"{scenario.n_learners} learning vehicles"
        )
    initial, info = p.place(config.model, config.seed)
    polygon = Polygon.from_points(config.world.vertices)
    points = np.concatenate((initial.r, initial.dest))
    if not polygon.contains(points).all():
        raise ConfigError(
            f"{origin}: preset {name!r} places cars or destinations outside "
            f"{scenario.polygon_source} (it needs the paper's 5000-unit square: 100 m at "
            "maxSpeed x step-length = 0.02 m)"
        )
    return initial, {"name": name, **info}


def scenario_layout(scenario: Scenario, config: RunConfig) -> Layout:
    """The keyed :class:`~bridge.sim.layout.Layout` of a scenario's per-vehicle and per-flow
    ``bridge.start``, ``heading``, ``goals`` and ``on_arrival`` (model units), one row per
    vehicle or flow in file order: each row applies when its vehicle (every vehicle of its
    flow) departs, in either backend.

    Raises:
        ConfigError: naming the file, vehicle and param of a start or goal outside the
            driving polygon.
    """
    polygon = Polygon.from_points(config.world.vertices)
    for lay in scenario.layouts:
        for key, points in (("start", [lay.start]), ("goals", lay.goals)):
            inside = polygon.contains(np.array(points, dtype=np.float64))
            if not inside.all():
                x, y = points[int(np.argmin(inside))]
                raise ConfigError(
                    f"{lay.where}: {PREFIX}{key} point ({x:g}, {y:g}) lies outside "
                    f"{scenario.polygon_source} (model units: the polygon is "
                    f"{_extent(config.world.vertices)})"
                )
    lays = scenario.layouts
    return Layout(
        np.array([lay.start for lay in lays], dtype=np.float64),
        np.array([lay.heading for lay in lays], dtype=np.float64),
        np.array([lay.goals[0] for lay in lays], dtype=np.float64),
        goals=tuple(np.array(lay.goals[1:], dtype=np.float64).reshape(-1, 2) for lay in lays),
        on_arrival=tuple(lay.on_arrival for lay in lays),
        ids=tuple(lay.id for lay in lays),
        flows=frozenset(lay.id for lay in lays if lay.flow),
    )


MS = 1000  # SUMO keeps time in integer milliseconds


def _ms(seconds: float) -> int:
    return math.floor(seconds * MS + 0.5)  # SUMO's string2time rounding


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
    def of(scenario: Scenario, stay: float | None = None) -> Departures:
        """The scenario's learners; ``stay`` (s): the scenario's ``bridge.stay``, for those
        without their own.

        Raises:
            ConfigError: naming the file, element and attribute of a departure the
                standalone world cannot replay (``triggered``, a random flow, a flow
                without a rate).
        """
        streams = []
        for e in scenario.entries:
            s = e.stay if e.stay is not None else stay
            steps = None if s is None else math.ceil((s - 1e-9) / scenario.step_length)
            streams.append([e.id, e.tag == "flow", *_stream(e, _ms(scenario.begin)), steps, 0])
        return Departures(streams, _ms(scenario.begin), _ms(scenario.step_length))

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


MS = 1000  # SUMO keeps time in integer milliseconds


def _ms(seconds: float) -> int:
    return math.floor(seconds * MS + 0.5)  # SUMO's string2time rounding


def _stream(e: LearnerEntry, begin_ms: int) -> tuple[int, int, int | None, int | None]:
    """``(first ms, period ms, number or None, end ms or None)`` of a vehicle or flow."""
    a = dict(e.attrs)

    def seconds(name: str, positive: bool = False) -> float:
        text = a[name]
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

    if e.tag != "flow":
        return (_ms(seconds("depart")) if "depart" in a else begin_ms), 1, 1, None
    if "probability" in a:
        raise ConfigError(
            f"{e.where}: probability={a['probability']!r} (a random flow) cannot "
            "be replayed by bridge kinematic --scenario: give period, "
            "vehsPerHour or number"
        )
    first = _ms(seconds("begin")) if "begin" in a else begin_ms
    end = _ms(seconds("end")) if "end" in a else None
    number = None
    if "number" in a:
        try:
            number = int(a["number"])
        except ValueError:
            raise ConfigError(f"{e.where}: number={a['number']!r} is not an integer") from None
    rate = [k for k in ("period", "vehsPerHour", "perHour") if k in a]
    if rate:
        k = rate[0]
        period = _ms(seconds(k, True)) if k == "period" else _ms(3600.0 / seconds(k, True))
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


def _extent(vertices) -> str:
    v = np.asarray(vertices, dtype=np.float64)
    (x0, y0), (x1, y1) = v.min(0), v.max(0)
    return f"({x0:g}, {y0:g}) - ({x1:g}, {y1:g})"


def _check(build, origin: str):
    try:
        return build()
    except ConfigError as e:
        raise ConfigError(f"{origin}: {e}") from None
    except TypeError as e:  # a wrong type slipped through a parser
        raise ConfigError(f"{origin}: {e}") from None
