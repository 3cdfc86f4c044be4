"""A scenario's obstacles: ``<poly type="bridge.obstacle">`` and, on request, its buildings.

Pure parsing (no libsumo), like :mod:`bridge.sumo.scenario`, whose driving polygon they
lie in: every obstacle is a polygon in net coordinates (m) in an additional file, becomes
one polygon of :attr:`bridge.core.config.WorldConfig.obstacles` (model units, the driving
polygon's frame divided by the unit) and is a hole of the driving area
(:class:`bridge.core.area.Area`): no spawn or destination in it, each of its edges a wall.

- ``bridge.obstacle`` polygons must be simple and lie in the driving polygon (they may
  touch its boundary from inside);
- with ``bridge.buildings`` = ``on`` (a scenario key) every ``<poly>`` of a building type
  (:func:`is_building`: ``building``, what SUMO's ``polyconvert`` writes for OSM
  buildings with its typemap ``osmPolyconvert.typ.xml``, or ``building.<value>`` with
  ``--osm.keep-full-type``, e.g. ``building.yes``, ``building.house``) whose area meets
  the driving polygon's is an obstacle too: one inside as it is, one across its boundary
  clipped to it (shapely's intersection, each part an obstacle of its own); buildings
  outside it, or only touching it, are left out. Only those met are checked;
- a learner's ``bridge.start`` or ``bridge.goals`` inside an obstacle is refused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bridge.core.errors import ConfigError
from bridge.core.routing import convex
from bridge.core.world import Polygon
from bridge.sim.settings import PREFIX
from bridge.sumo.files import poly_points, typed_polys

OBSTACLE_POLY_TYPE = "bridge.obstacle"
#: the ``type`` of an OSM building imported by ``polyconvert`` (``osmPolyconvert.typ.xml``:
#: ``<polygonType id="building" name="building">``); ``--osm.keep-full-type`` appends the
#: tag's value after a dot
BUILDING_TYPE = "building"


def is_building(poly_type: str | None) -> bool:
    """A building's polygon type: ``building`` or ``building.<value>``."""
    t = poly_type or ""
    return t == BUILDING_TYPE or t.startswith(BUILDING_TYPE + ".")


@dataclass(frozen=True)
class Obstacle:
    """One obstacle polygon.

    Attributes:
        points: its vertices ``((x, y), ...)`` without a repeated closing point (m in a
            :class:`~bridge.sumo.scenario.Scenario`, model units after :func:`scaled`).
        where: ``"<file>: poly '<id>'"`` for messages.
        clipped: a building cut to the driving polygon.
    """

    points: tuple[tuple[float, float], ...]
    where: str
    clipped: bool = False


def _open(points) -> tuple[tuple[float, float], ...]:
    pts = tuple(points)
    return pts[:-1] if len(pts) > 3 and pts[0] == pts[-1] else pts


def _attrs(path, el) -> tuple[str, str, str]:
    """``(where, shape, geo)`` of a ``<poly>`` element."""
    return f"{path}: poly '{el.get('id')}'", el.get("shape", ""), el.get("geo", "false")


def read_obstacles(trees, driving, driving_where: str, location: dict) -> tuple[Obstacle, ...]:
    """Every ``<poly type="bridge.obstacle">`` of the files, in file order (m).

    Args:
        trees: ``[(path, root element)]`` of the scenario's route and additional files.
        driving: the driving polygon's vertices (m); driving_where: its name.
        location: the net's ``<location>`` (a geo shape's projection: ``poly_points``).

    Raises:
        ConfigError: naming the file and poly of one that is degenerate,
            self-intersecting, or not inside the driving polygon.
    """
    marked = typed_polys(trees, OBSTACLE_POLY_TYPE)
    if not marked:
        return ()  # (most scenarios: no shapely import, a tenth of a second)
    import shapely

    outer = shapely.Polygon(driving)
    found = []
    for path, el in marked:
        where, shape, geo = _attrs(path, el)
        points = poly_points(shape, geo, location, where)
        check_simple(points, where)
        Polygon.from_points(points, what=where)
        if not outer.covers(shapely.Polygon(points)):
            raise ConfigError(f"{where} {_outside(points, outer)} {driving_where}")
        found.append(Obstacle(_open(points), where))
    return tuple(found)


def _outside(points, outer) -> str:
    """How an obstacle leaves the driving polygon ``outer`` (shapely), for the message."""
    import shapely

    for k, (x, y) in enumerate(points):
        if not outer.covers(shapely.Point(x, y)):
            return f"is not inside the driving polygon: point {k + 1} ({x:g}, {y:g}) lies outside"
    return "is not inside the driving polygon: its edges cross the boundary of"


def building_polys(trees) -> tuple[tuple[str, str, str], ...]:
    """``(where, shape, geo)`` of every ``<poly>`` of a building type (:func:`is_building`),
    unparsed: they are read only when ``bridge.buildings`` is on."""
    return tuple(
        _attrs(path, el)
        for path, root in trees
        for el in root.iter("poly")
        if is_building(el.get("type"))
    )


def buildings(polys, driving, location: dict) -> tuple[Obstacle, ...]:
    """The buildings whose area meets the driving polygon's, in file order (m): each one
    inside as it is, each one across its boundary clipped to it (every part of the
    intersection an obstacle of its own, holes filled: they are walled in).

    Args:
        polys: from :func:`building_polys`; driving: the driving polygon's vertices (m);
            location: the net's ``<location>`` (a geo shape's projection).

    Raises:
        ConfigError: naming the file and poly of a building met that is degenerate or
            self-intersecting.
    """
    import shapely

    outer = shapely.Polygon(driving)
    x0, y0, x1, y1 = outer.bounds
    found = []
    for where, shape, geo in polys:
        points = poly_points(shape, geo, location, where)
        if points:
            v = np.array(points)
            if (
                v[:, 0].max() <= x0
                or v[:, 0].min() >= x1
                or v[:, 1].max() <= y0
                or v[:, 1].min() >= y1
            ):
                continue  # cheap: most of a city's buildings lie far off
        check_simple(points, where)
        shape = shapely.Polygon(points)
        if outer.covers(shape):
            found.append(Obstacle(_open(points), where))
            continue
        cut = outer.intersection(shape)
        parts = getattr(cut, "geoms", [cut])
        for part in parts:
            if part.geom_type == "Polygon" and part.area > 1e-9 * shape.area:
                ring = shapely.geometry.polygon.orient(part, 1.0).exterior.coords
                found.append(Obstacle(_open(tuple(map(tuple, ring))), where, clipped=True))
    return merged(tuple(found))


def merged(found: tuple[Obstacle, ...]) -> tuple[Obstacle, ...]:
    """Buildings that overlap or share a wall, as one obstacle each group (their union,
    holes filled), in the order of each group's first; the others as they are. OSM maps
    them so (a building and its part, a terrace of houses), where obstacles written by
    hand that overlap are refused (``bridge.core.area.check_holes``)."""
    import shapely

    if len(found) < 2:
        return found
    shapes = [shapely.Polygon(o.points) for o in found]
    tree = shapely.STRtree(shapes)
    a, b = tree.query(shapes, predicate="intersects")
    links = [(i, j) for i, j in zip(a.tolist(), b.tolist(), strict=True) if i < j]
    links = [(i, j) for i, j in links if shapes[i].intersection(shapes[j]).length > 0.0]
    if not links:
        return found
    group = list(range(len(found)))  # union-find over the linked pairs

    def root(k: int) -> int:
        while group[k] != k:
            k = group[k]
        return k

    for i, j in links:
        ri, rj = root(i), root(j)
        group[max(ri, rj)] = min(ri, rj)
    members: dict[int, list[int]] = {}
    for k in range(len(found)):
        members.setdefault(root(k), []).append(k)
    out = []
    for first, ks in members.items():
        if len(ks) == 1:
            out.append(found[first])
            continue
        union = shapely.unary_union([shapes[k] for k in ks])
        if union.geom_type != "Polygon":  # (linked pairs share a length: not expected)
            out.extend(found[k] for k in ks)
            continue
        ring = shapely.geometry.polygon.orient(shapely.Polygon(union.exterior), 1.0)
        where = f"{found[first].where} (merged with {len(ks) - 1} it overlaps or touches)"
        clipped = any(found[k].clipped for k in ks)
        out.append(Obstacle(_open(tuple(map(tuple, ring.exterior.coords))), where, clipped))
    return tuple(out)


def world_obstacles(scenario, chosen: dict, metres: float) -> tuple:
    """The run's obstacles for :attr:`~bridge.core.config.WorldConfig.obstacles` (model
    units): the scenario's ``bridge.obstacle`` polygons, then, with ``bridge.buildings``
    on, its buildings (:func:`buildings`); a learner's start or goal inside one refused.

    Args:
        scenario: a :class:`~bridge.sumo.scenario.Scenario`.
        chosen: the run's ``key -> (value, origin)`` (``buildings``: bool).
        metres: one model unit in m.

    Raises:
        ConfigError: a building refused by :func:`buildings`, or a layout point inside
            an obstacle (:func:`check_clear`).
    """
    found = scenario.obstacles
    if chosen.get("buildings", (False, ""))[0]:
        location = dict(scenario.net_location)
        found = found + buildings(scenario.building_polys, scenario.polygon_m, location)
    obstacles = scaled(found, metres)
    check_clear(scenario.layouts, obstacles)
    return tuple(o.points for o in obstacles)


def scaled(obstacles, metres: float) -> tuple[Obstacle, ...]:
    """The obstacles in model units (``metres``: one unit in m)."""
    return tuple(
        Obstacle(tuple((x / metres, y / metres) for x, y in o.points), o.where, o.clipped)
        for o in obstacles
    )


def check_clear(layouts, obstacles) -> None:
    """Refuse a learner's ``bridge.start`` or ``bridge.goals`` point inside an obstacle.

    Args:
        layouts: the scenario's :class:`~bridge.sumo.learners.LearnerLayout` rows (model
            units); obstacles: in model units.
    """
    for ob in obstacles:
        polygon = Polygon.from_points(ob.points, what=ob.where)
        for lay in layouts:
            for key, points in (("start", [lay.start]), ("goals", lay.goals)):
                inside = polygon.contains(np.array(points, dtype=np.float64))
                if inside.any():
                    x, y = points[int(np.argmax(inside))]
                    raise ConfigError(
                        f"{lay.where}: {PREFIX}{key} point ({x:g}, {y:g}) lies inside the "
                        f"obstacle {ob.where} (model units)"
                    )


# -- simple polygons (the driving polygon's check too) ---------------------------------


def check_simple(points, where: str) -> None:
    """Refuse a polygon whose boundary crosses itself or that encloses no area (naming
    which), before anything draws spawns in it. A bow-tie is self-intersecting even when
    its signed area is zero."""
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
    if convex(np.array(pts), strict=True):
        return  # (most driving areas: simple without shapely's import, a tenth of a second)
    import shapely  # only here: the scenario check is its one user

    if not shapely.LinearRing(pts).is_simple:
        pair = first_crossing(pts)
        at = f" (edges {pair[0]} and {pair[1]} cross)" if pair else ""
        raise ConfigError(f"{where} is self-intersecting{at}: give a simple polygon")


def first_crossing(pts) -> tuple[int, int] | None:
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
