"""Shortest paths inside a non-convex driving area: the next corner to steer for.

The free space is the :class:`~bridge.core.area.Area` shrunk by a margin (shapely's
buffer with mitred joins: every wall grown by the margin, its corners kept sharp), so a
body whose centre stays in it keeps at least the margin from every wall. A shortest path
between two points of a polygon with holes is a polyline bending only at the free space's
reflex corners (the grown obstacles' corners, the inner corners of an L); those corners and
the straight segments between them that stay in the free space are a visibility graph,
whose shortest paths (networkx) are worked out once. Per step, :meth:`Router.steer` tests
which corners each body sees (numpy, every body against every corner and wall edge at once)
and takes the one that starts the shortest path to its destination, or keeps the corner it
steered for the step before while that way is not much longer (:meth:`Router.choose`); the
corners each destination sees, and with them the rest of the path, are cached per
destination.

A point outside the free space (a car squeezed into the margin, a destination drawn within
the margin of a wall, a car that left the area) is planned for from the free space's point
nearest to it, nudged inside by a hair; the path still ends at the destination itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bridge.core import libm
from bridge.core.area import Area, edges
from bridge.core.errors import ConfigError

#: destinations whose corner distances are cached; the cache is emptied when it is full
CACHE_LIMIT = 4096
_NUDGE = 1e-7  # how far a snapped point is pushed inside, relative to the area's diagonal
_TIE = 1e-9  # path lengths closer than this (relative) are ties


def needed(area: Area) -> bool:
    """Whether straight lines can leave the area: it has holes or its polygon is not convex.

    Where this is False every destination is seen straight from every point of the area
    and a :class:`Router` would hand back the destinations unchanged: build none.
    """
    return bool(area.holes) or not convex(area.outer.vertices)


def convex(vertices: np.ndarray, strict: bool = False) -> bool:
    """Whether a simple polygon ``[k, 2]`` is convex (collinear vertices allowed).

    With ``strict``, any ring: whether it turns the same way at every vertex, by more than
    round-off (no straight or reversed vertex), and once round in all, which makes it a
    strictly convex polygon, simple by that alone (:func:`bridge.sumo.obstacles.check_simple`
    needs no self-intersection test for it).
    """
    v = np.asarray(vertices, dtype=np.float64)
    d = np.roll(v, -1, axis=0) - v
    e = np.roll(d, -1, axis=0)
    cross = d[:, 0] * e[:, 1] - d[:, 1] * e[:, 0]
    turns = libm.atan2(cross, (d * e).sum(1))
    bent = np.abs(cross) > 1e-12 * np.hypot(*d.T) * np.hypot(*e.T)
    if strict and not bent.all():
        return False
    one_way = np.all(cross[bent] > 0) or np.all(cross[bent] < 0)
    return bool(one_way and abs(abs(turns.sum()) - 2 * np.pi) < 1e-6)  # (not a star)


@dataclass(frozen=True)
class FreeSpace:
    """The free space's rings as arrays, in coordinates shifted by ``origin``.

    Attributes:
        origin: ``[2]`` subtracted from every point (the area's centre, for precision).
        edges: ``[e, 4]`` every ring's edges ``(x0, y0, x1, y1)``, the free side on the left.
        chain: ``[m, 2]`` the rings one after another, each closed (its first vertex again
            at its end), shifted: consecutive rows are an edge where ``joins``.
        joins: ``[m - 1]`` whether rows ``j`` and ``j + 1`` of ``chain`` are an edge (not
            the step from one ring to the next).
        corners: ``[c, 2]`` the reflex corners (where a shortest path may bend).
        shifted_corners: ``corners - origin``.
        parts: how many separate pieces the free space has (a gap narrower than twice the
            margin splits the area; no path joins two pieces).
        geometry: the shapely free space (unshifted), for figures and tests.
    """

    origin: np.ndarray
    edges: np.ndarray
    chain: np.ndarray
    joins: np.ndarray
    corners: np.ndarray
    shifted_corners: np.ndarray
    parts: int
    geometry: object


def free_space(area: Area, margin: float) -> FreeSpace:
    """The area shrunk by ``margin`` (model units), as :class:`FreeSpace`.

    Raises:
        ConfigError: for a negative margin, or one that leaves no free space.
    """
    import shapely

    if not margin >= 0:
        raise ConfigError(f"the routing margin must be >= 0, got {margin!r}")
    ground = shapely.Polygon(area.outer.vertices)
    if area.holes:
        ground = ground.difference(
            shapely.union_all([shapely.Polygon(h.vertices) for h in area.holes])
        )
    free = shapely.orient_polygons(ground.buffer(-margin, join_style="mitre"))
    pieces = [g for g in shapely.get_parts(free) if isinstance(g, shapely.Polygon)]
    if not pieces or free.area <= 0:
        raise ConfigError(
            f"a routing margin of {margin:g} leaves no room in the driving area "
            "(it is narrower than twice the margin everywhere)"
        )
    lo, hi = area.outer.vertices.min(0), area.outer.vertices.max(0)
    origin = 0.5 * (lo + hi)
    rings = [np.asarray(p.exterior.coords)[:-1] for p in pieces]
    rings += [np.asarray(i.coords)[:-1] for p in pieces for i in p.interiors]
    edge_rows, corners = [], []
    for ring in rings:
        edge_rows.append(edges(ring))
        d_in, d_out = ring - np.roll(ring, 1, axis=0), np.roll(ring, -1, axis=0) - ring
        cross = d_in[:, 0] * d_out[:, 1] - d_in[:, 1] * d_out[:, 0]
        scale = np.hypot(*d_in.T) * np.hypot(*d_out.T)
        corners.append(ring[cross < -1e-9 * scale])  # a right turn: free side reflex
    shifted = np.concatenate(edge_rows) - np.tile(origin, 2)
    corners = np.concatenate(corners) if corners else np.zeros((0, 2))
    chain = np.concatenate([np.concatenate((g, g[:1])) for g in rings]) - origin
    joins = np.ones(len(chain) - 1, bool)
    joins[np.cumsum([len(g) + 1 for g in rings])[:-1] - 1] = False
    return FreeSpace(origin, shifted, chain, joins, corners, corners - origin, len(pieces), free)


@dataclass(frozen=True)
class Goal:
    """What one destination needs of the visibility graph.

    Attributes:
        point: ``[2]`` its planning point (shifted; inside the free space).
        rest: ``[c]`` the shortest length from each corner to it (inf: none).
        last: ``[c]`` the last corner of that path (-1: none).
        cross, side: its :meth:`Router.terms` (``[m]``, ``[m - 1]``).
    """

    point: np.ndarray
    rest: np.ndarray
    last: np.ndarray
    cross: np.ndarray
    side: np.ndarray


def _cross(ax, ay, bx, by):
    return ax * by - ay * bx


class Router:
    """The next corner of each body's shortest path inside the free space.

    Deterministic: corners in the order of the free space's rings, ties of equal path
    length broken towards the corner farther along the path, then the lower index.

    Args:
        area: the driving area.
        margin: how far the path keeps from every wall (model units): the car's half-width
            plus a little.

    Raises:
        ConfigError: as :func:`free_space` does.
    """

    def __init__(self, area: Area, margin: float) -> None:
        self.area, self.margin = area, float(margin)
        self.free = free = free_space(area, self.margin)
        lo, hi = area.outer.vertices.min(0), area.outer.vertices.max(0)
        self.nudge = _NUDGE * float(np.hypot(*(hi - lo)))
        a, b = free.chain[:-1], free.chain[1:]
        d = (b - a) * free.joins[:, None]  # (zero across the step between rings: no edge)
        self._edge_line = d[:, 0], d[:, 1], d[:, 0] * a[:, 1] - d[:, 1] * a[:, 0]
        c = free.shifted_corners
        self._corner_cross, self._corner_side = self.terms(c)  # [c, m], [c, m - 1]
        self._a = free.edges[None, :, :2]
        self._d = free.edges[None, :, 2:] - self._a
        self._dd = np.maximum((self._d * self._d).sum(2), 1e-300)
        self._left = np.stack((-self._d[..., 1], self._d[..., 0]), axis=2)
        self._left /= np.sqrt(self._dd)[..., None]
        self.graph = self.visibility_graph()
        self.distance = np.full((len(c), len(c)), np.inf)
        self._paths: dict[int, dict[int, list[int]]] = {}
        import networkx as nx

        for src, (dist, paths) in nx.all_pairs_dijkstra(self.graph, weight="weight"):
            self.distance[src, list(dist)] = list(dist.values())
            self._paths[src] = paths
        self._goals: dict[bytes, Goal] = {}
        self._last: tuple[bytes, tuple[np.ndarray, ...]] | None = None

    def visibility_graph(self):
        """The corners (nodes ``0..c-1``) and the segments between them that the free space
        covers (shapely, its boundary included), weighted by their lengths: a
        ``networkx.Graph``."""
        import networkx as nx
        import shapely

        c = self.free.corners
        shapely.prepare(self.free.geometry)
        i, j = np.triu_indices(len(c), 1)
        lines = shapely.linestrings(np.stack((c[i], c[j]), axis=1))
        seen = shapely.covers(self.free.geometry, lines) if len(i) else np.zeros(0, bool)
        graph = nx.Graph()
        graph.add_nodes_from(range(len(c)))
        for a, b in zip(i[seen], j[seen], strict=True):
            graph.add_edge(int(a), int(b), weight=float(np.hypot(*(c[a] - c[b]))))
        return graph

    # -- the free space, as numpy tests ------------------------------------------------

    def inside(self, p: np.ndarray) -> np.ndarray:
        """Even-odd rule over every ring: shifted ``p [k, 2]`` -> ``[k]`` bool."""
        ax, ay, bx, by = (x[None] for x in self.free.edges.T)
        px, py = p[:, 0:1], p[:, 1:2]
        straddles = (ay > py) != (by > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_cross = ax + (py - ay) * (bx - ax) / (by - ay)
        return (straddles & (px < x_cross)).sum(1) % 2 == 1

    def into(self, p: np.ndarray) -> np.ndarray:
        """The planning points of shifted points ``p [k, 2]``: those outside the free space
        or on one of its corners (closer than the nudge) moved to the boundary's nearest
        point and the nudge inside, the rest as they are (a point on an edge sees what a
        point beside it sees: a segment leaving the free space there crosses in again).

        Inside: away from the point outside, or where it lies on the boundary, along the
        bisector of the free sides of the nearest edges (both edges of a corner), so that
        a body on a corner sees round it and not across the obstacle the corner belongs to.
        """
        c = self.free.shifted_corners
        gap2 = (p[:, None, 0] - c[:, 0]) ** 2 + (p[:, None, 1] - c[:, 1]) ** 2
        move = (gap2.min(1, initial=np.inf) < self.nudge**2) | ~self.inside(p)
        if not move.any():
            return p
        q, a, d, left = p[move], self._a, self._d, self._left
        t = np.clip(((q[:, None] - a) * d).sum(2) / self._dd, 0.0, 1.0)
        near = a + t[..., None] * d  # [k, e, 2] the nearest point of each edge
        dist = np.hypot(near[..., 0] - q[:, 0:1], near[..., 1] - q[:, 1:2])
        k = dist.argmin(1)
        gap = dist[np.arange(len(q)), k]
        foot = near[np.arange(len(q)), k]
        on = gap <= 1e-3 * self.nudge
        bisector = ((dist <= gap[:, None] + 1e-3 * self.nudge)[..., None] * left).sum(1)
        away = np.where(on[:, None], bisector, foot - q)
        away /= np.maximum(np.hypot(*away.T), 1e-300)[:, None]
        p = p.copy()
        p[move] = foot + self.nudge * away
        return p

    def terms(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A point's share of the crossing tests: ``(cross(p, v) [k, m]`` for every vertex
        ``v`` of :attr:`FreeSpace.chain`, ``[k, m - 1]`` int8 the side of each edge's line
        ``p`` lies on (+1 left, -1 right, 0 on it or no edge))`` for shifted ``p [k, 2]``."""
        v = self.free.chain
        px, py = p[:, 0:1], p[:, 1:2]
        ex, ey, ek = self._edge_line
        side = np.sign(ex * py - ey * px - ek).astype(np.int8)
        return _cross(px, py, v[:, 0], v[:, 1]), side

    def clear(self, p: np.ndarray, q: np.ndarray, qterms=None, pterms=None) -> np.ndarray:
        """Whether each segment ``p[i] -> q[i]`` (shifted, ``[k, 2]``) crosses no wall edge
        of the free space: ``[k]`` bool. ``qterms``, ``pterms``: their :meth:`terms`.

        An edge is crossed when its ends lie on both sides of the segment's line and the
        segment's ends on both sides of the edge's. A vertex exactly on the segment's line
        counts as lying to its left (the same number for both its edges), so a segment
        that enters an obstacle through a vertex (a diagonal through a pillar's corners)
        is blocked; one that only grazes a corner may be blocked too, at no cost: the path
        through that corner is as long. Running along an edge crosses nothing.
        """
        p_cross, p_side = self.terms(p) if pterms is None else pterms
        q_cross, q_side = self.terms(q) if qterms is None else qterms
        pq = _cross(p[:, 0], p[:, 1], q[:, 0], q[:, 1])[:, None]
        left = q_cross - p_cross >= -pq  # orientation (p, q, v) >= 0
        straddles = left[:, :-1] != left[:, 1:]
        return ~(straddles & (p_side * q_side < 0)).any(1)

    def sees(self, p: np.ndarray, pterms=None) -> np.ndarray:
        """Whether each shifted point ``p [k, 2]`` sees each corner: ``[k, c]`` bool.

        The test of :meth:`clear` for every point and corner at once: the orientation
        of a vertex against the segment point -> corner is split into the corner's term
        (worked out once) and the point's, so the ``[k, c, m]`` test is a subtraction and
        a few compares.
        """
        c = self.free.shifted_corners
        p_cross, p_side = self.terms(p) if pterms is None else pterms
        pc = _cross(p[:, 0:1], p[:, 1:2], c[:, 0], c[:, 1])  # [k, c]
        left = self._corner_cross[None] - p_cross[:, None, :] >= -pc[:, :, None]
        straddles = left[:, :, :-1] != left[:, :, 1:]
        return ~(straddles & (p_side[:, None, :] * self._corner_side < 0)).any(2)

    # -- paths ---------------------------------------------------------------------------

    def goal(self, dest: np.ndarray) -> Goal:
        """What a destination ``dest [2]`` (model units) needs of the graph (cached)."""
        key = dest.tobytes()
        hit = self._goals.get(key)
        if hit is None:
            if len(self._goals) >= CACHE_LIMIT:
                self._goals.clear()
            d = self.into(dest[None] - self.free.origin)
            c = self.free.shifted_corners
            last_leg = np.where(self.sees(d)[0], np.hypot(*(c - d).T), np.inf)
            total = self.distance + last_leg[None]
            length = total.min(1, initial=np.inf)
            last = np.where(np.isfinite(length), total.argmin(1) if len(c) else 0, -1)
            d_cross, d_side = self.terms(d)
            hit = Goal(d[0], length, last, d_cross[0], d_side[0])
            self._goals[key] = hit
        return hit

    def goals(self, dest: np.ndarray) -> tuple[np.ndarray, ...]:
        """Every row's :class:`Goal` of ``dest [n, 2]``, stacked: ``(point [n, 2], rest [n,
        c], cross [n, m], side [n, m - 1])``; the last destinations asked for are kept (they
        change seldom: when one is reached)."""
        key = dest.tobytes()
        if self._last is None or self._last[0] != key:
            rows = [self.goal(x) for x in dest]
            stacked = tuple(
                np.array([getattr(g, f) for g in rows]).reshape(len(rows), *shape)
                for f, shape in (
                    ("point", (2,)),
                    ("rest", (len(self.free.corners),)),
                    ("cross", (len(self.free.chain),)),
                    ("side", (len(self.free.chain) - 1,)),
                )
            )
            self._last = (key, stacked)
        return self._last[1]

    def first(self, p: np.ndarray, rest: np.ndarray, pterms=None) -> np.ndarray:
        """The first corner of each shortest path from the shifted planning points ``p [k,
        2]`` that do not see their destinations, whose :attr:`Goal.rest` rows are ``rest
        [k, c]``: ``[k]`` corner index, -1 where no path joins them."""
        return self._first(p, rest, pterms)[0]

    def _first(self, p: np.ndarray, rest: np.ndarray, pterms=None) -> tuple:
        """:meth:`first`, and the ``[k, c]`` lengths of the paths through each corner seen
        (inf: not seen) and the ``[k, c]`` distances to the corners."""
        if not len(self.free.corners):
            none = np.zeros((len(p), 0))
            return np.full(len(p), -1), none, none
        c = self.free.shifted_corners
        reach = np.hypot(p[:, None, 0] - c[None, :, 0], p[:, None, 1] - c[None, :, 1])
        cost = np.where(self.sees(p, pterms), reach + rest, np.inf)
        best = cost.min(1, keepdims=True)
        tied = cost <= best + _TIE * (1.0 + best)
        pick = np.where(tied, rest, np.inf).argmin(1)  # the tie farthest along
        return np.where(np.isfinite(best[:, 0]), pick, -1), cost, reach

    def steer(self, r: np.ndarray, dest: np.ndarray, kept=None, hold: float = 0.0) -> np.ndarray:
        """The point each body steers for: its destination where the straight way there
        stays in the free space, else a corner (:meth:`choose`).

        Returns:
            ``[n, 2]``: rows of ``dest`` (its values bit for bit) or of :attr:`corners`.
        """
        return self.points(self.choose(r, dest, kept, hold), dest)

    def points(self, k: np.ndarray, dest: np.ndarray) -> np.ndarray:
        """The point each of :meth:`choose`'s ``k [n]`` names, ``[n, 2]``: the row of
        ``dest`` (its values bit for bit) where ``k`` is -1, else the corner."""
        out = np.array(dest, dtype=np.float64).reshape(-1, 2)
        out[k >= 0] = self.free.corners[k[k >= 0]]
        return out

    def choose(self, r: np.ndarray, dest: np.ndarray, kept=None, hold: float = 0.0) -> np.ndarray:
        """The corner each body steers for: ``[n]`` indices into :attr:`corners`, -1 where
        it steers for its destination (in sight, or no path joins the two: separate pieces
        of the free space).

        Without ``kept``, the first corner of the shortest path. With it (the corner each
        body steered for the step before, -1 none), a body keeps its corner while that
        corner is in sight, at least ``hold`` away, not behind it (the shortest path's
        first corner is not the one after it on its own path) and the way through it at
        most ``hold`` longer than the shortest: a body pushed across the line where two
        ways round an obstacle are equally long does not turn back and forth between
        them.

        Args:
            r: ``[n, 2]`` positions (model units).
            dest: ``[n, 2]`` destinations.
            kept: ``[n]`` int, or None.
            hold: how much longer a kept way may be (model units).
        """
        r = np.asarray(r, dtype=np.float64).reshape(-1, 2)
        dest = np.asarray(dest, dtype=np.float64).reshape(-1, 2)
        out = np.full(len(r), -1)
        d, rest, d_cross, d_side = self.goals(dest)
        p = self.into(r - self.free.origin)
        p_cross, p_side = pterms = self.terms(p)
        todo = np.flatnonzero(~self.clear(p, d, (d_cross, d_side), pterms))
        if not len(todo):
            return out
        k, cost, reach = self._first(p[todo], rest[todo], (p_cross[todo], p_side[todo]))
        if kept is not None and cost.shape[1]:
            old = np.asarray(kept)[todo]
            rows = np.arange(len(todo))
            was = np.where(old >= 0, old, 0)
            best = cost[rows, np.where(k >= 0, k, 0)]
            may = (old >= 0) & (k >= 0) & (old != k) & (reach[rows, was] >= hold)
            may &= cost[rows, was] <= best + hold  # (inf: not in sight, or no way on)
            for j in np.flatnonzero(may):
                if self.after(int(old[j]), dest[todo[j]]) != k[j]:
                    k[j] = old[j]
        out[todo] = k
        return out

    def after(self, corner: int, dest: np.ndarray) -> int:
        """The corner after ``corner`` on its shortest path to ``dest [2]``: an index into
        :attr:`corners`, -1 where the destination comes next (or no path joins them)."""
        last = int(self.goal(dest).last[corner])
        path = self._paths[corner].get(last, ()) if last >= 0 else ()
        return path[1] if len(path) > 1 else -1

    def path(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """The whole shortest path from ``a [2]`` to ``b [2]`` (model units): ``[k, 2]``,
        ``a``, the corners it bends at, ``b`` (``[a, b]`` when straight or when none)."""
        a = np.asarray(a, dtype=np.float64).reshape(1, 2)
        b = np.asarray(b, dtype=np.float64).reshape(1, 2)
        goal = self.goal(b[0])
        p = self.into(a - self.free.origin)
        k = -1 if self.clear(p, goal.point[None])[0] else int(self.first(p, goal.rest[None])[0])
        if k < 0:
            return np.concatenate((a, b))
        corners = self._paths[k][int(goal.last[k])]
        return np.concatenate((a, self.free.corners[corners], b))

    @property
    def corners(self) -> np.ndarray:
        """``[c, 2]`` the free space's reflex corners (model units), the graph's nodes."""
        return self.free.corners
