"""Shortest paths inside non-convex areas, against analytic corners, a brute-force grid and
shapely's distances to the walls (each computed without the router)."""

import numpy as np
import pytest
import shapely
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from bridge.core.area import Area
from bridge.core.config import WorldConfig
from bridge.core.errors import ConfigError
from bridge.core.routing import Router, convex, needed

S = 5000.0
SQUARE = ((0.0, 0.0), (S, 0.0), (S, S), (0.0, S))
L_SHAPE = ((0.0, 0.0), (S, 0.0), (S, 2000.0), (2000.0, 2000.0), (2000.0, S), (0.0, S))
M = 80.0  # the margin: half a car's width (70) and a little
X0 = (1000.0, 2300.0, 3600.0)
PILLARS = tuple(
    ((x, y), (x + 400.0, y), (x + 400.0, y + 400.0), (x, y + 400.0)) for x in X0 for y in X0
)


def area(polygon=SQUARE, obstacles=()):
    return Area.of(WorldConfig(polygon=polygon, obstacles=obstacles, walls=True))


def walls_of(a: Area):
    """Every wall as one shapely geometry (the boundary and the obstacles, filled)."""
    parts = [shapely.LinearRing(a.outer.vertices)]
    parts += [shapely.Polygon(h.vertices) for h in a.holes]
    return shapely.union_all(parts)


def length(path):
    return float(np.hypot(*np.diff(path, axis=0).T).sum())


def test_needed_only_for_holes_or_a_non_convex_polygon():
    assert not needed(area())
    assert not needed(area(((0.0, 0.0), (S, 0.0), (S, 0.5 * S), (S, S), (0.0, S))))  # collinear
    assert needed(area(L_SHAPE))
    assert needed(area(obstacles=PILLARS[:1]))
    star = [(np.cos(a) * 1000, np.sin(a) * 1000) for a in np.arange(5) * 4 * np.pi / 5]
    assert not convex(np.array(star))  # every turn the same way, but twice around
    assert convex(np.array(SQUARE)) and convex(np.array(SQUARE[::-1]))


def test_round_the_corner_of_an_l_the_first_waypoint_is_the_inner_corner_offset():
    router = Router(area(L_SHAPE), M)
    r = np.array([[4500.0, 1000.0], [4000.0, 300.0], [1000.0, 4500.0]])
    dest = np.array([[1000.0, 4500.0], [300.0, 4000.0], [4500.0, 1500.0]])
    corner = np.array([2000.0 - M, 2000.0 - M])  # the inner corner, the margin off each wall
    assert np.abs(router.steer(r, dest) - corner).max() < 1e-9
    path = router.path(r[0], dest[0])
    assert np.abs(path - [r[0], corner, dest[0]]).max() < 1e-9
    # seen straight: the destination itself, bit for bit
    near = np.array([[4500.0, 1000.0], [1000.0, 1000.0]])
    there = np.array([[1000.0, 300.0], [1000.0, 4800.0]])
    assert router.steer(near, there).tobytes() == there.tobytes()


def test_in_a_convex_area_steer_hands_back_the_destinations_bit_for_bit():
    router = Router(area(), M)
    rng = np.random.default_rng(0)
    r, dest = rng.uniform(0, S, (200, 2)), rng.uniform(0, S, (200, 2))  # margins included
    assert router.steer(r, dest).tobytes() == dest.tobytes()


def test_from_the_margin_or_outside_the_area_it_plans_from_the_nearest_free_point():
    router = Router(area(L_SHAPE), M)
    corner = [2000.0 - M, 2000.0 - M]
    # squeezed against the lower arm's bottom wall; outside, in the L's notch; far off
    r = np.array([[4000.0, 30.0], [3000.0, 2050.0], [9000.0, 1000.0], [4000.0, 30.0]])
    dest = np.array([[1000.0, 4500.0], [1000.0, 4500.0], [1000.0, 4500.0], [4500.0, 1900.0]])
    got = router.steer(r, dest)
    assert np.abs(got[:3] - corner).max() < 1e-9
    assert got[3].tobytes() == dest[3].tobytes()  # a destination in the margin, seen
    # from the notch the lower arm is seen: straight to a destination there
    assert router.steer(r[1:2], [[4500.0, 500.0]]).tolist() == [[4500.0, 500.0]]


def doorway(gap):
    """Two rooms 2000 x 2000 joined by a gap in a 400-thick wall, walls against the boundary."""
    lo, hi = 1000.0 - gap / 2, 1000.0 + gap / 2
    wall = (((2000.0, 0.0), (2400.0, 0.0), (2400.0, lo), (2000.0, lo)),)
    wall += (((2000.0, hi), (2400.0, hi), (2400.0, 2000.0), (2000.0, 2000.0)),)
    return area(((0.0, 0.0), (4400.0, 0.0), (4400.0, 2000.0), (0.0, 2000.0)), wall)


def test_through_a_doorway_the_path_passes_the_gap():
    a = doorway(280.0)  # two car widths
    router = Router(a, M)
    walls = walls_of(a)
    for start, end in (((300.0, 200.0), (4100.0, 1800.0)), ((1900.0, 1900.0), (2500.0, 100.0))):
        path = router.path(np.array(start), np.array(end))
        line = shapely.LineString(path)
        assert shapely.distance(line, walls) >= M - 1e-6  # clear of every wall by the margin
        gap = line & shapely.box(2000.0, 0.0, 2400.0, 2000.0)
        assert gap.bounds[1] >= 860.0 + M - 1e-6 and gap.bounds[3] <= 1140.0 - M + 1e-6
    assert router.free.parts == 1


def test_a_gap_narrower_than_the_car_splits_the_area_and_steer_goes_straight():
    router = Router(doorway(100.0), M)
    assert router.free.parts == 2
    r, dest = np.array([[300.0, 200.0]]), np.array([[4100.0, 1800.0]])
    assert router.steer(r, dest).tobytes() == dest.tobytes()  # no path: left to the walls
    assert router.path(r[0], dest[0]).tolist() == [r[0].tolist(), dest[0].tolist()]


def test_a_margin_leaving_no_room_is_refused():
    with pytest.raises(ConfigError, match="a routing margin of 1200 leaves no room"):
        Router(doorway(280.0), 1200.0)
    with pytest.raises(ConfigError, match="margin must be >= 0"):
        Router(area(L_SHAPE), -1.0)


def grid_lengths(starts, ends, h=20.0):
    """Brute force: shortest 8-connected grid paths among the nodes (h/2 + k h) clear of
    the pillars grown by M (axis-aligned squares: grown, still squares) and inside the
    square shrunk by M; a diagonal step needs both orthogonal neighbours free."""
    k = int(S / h)
    xs = h / 2 + h * np.arange(k)
    gx, gy = np.meshgrid(xs, xs, indexing="ij")
    free = (gx > M) & (gx < S - M) & (gy > M) & (gy < S - M)
    for x in X0:
        for y in X0:
            free &= ~((gx > x - M) & (gx < x + 400 + M) & (gy > y - M) & (gy < y + 400 + M))
    index = np.arange(k * k).reshape(k, k)
    rows, cols, w = [], [], []
    for dx, dy in ((1, 0), (0, 1), (1, 1), (1, -1)):
        a = free[max(0, -dx) : k - max(0, dx), max(0, -dy) : k - max(0, dy)]
        ia = index[max(0, -dx) : k - max(0, dx), max(0, -dy) : k - max(0, dy)]
        b = free[max(0, dx) : k + min(0, dx), max(0, dy) : k + min(0, dy)]
        ib = index[max(0, dx) : k + min(0, dx), max(0, dy) : k + min(0, dy)]
        ok = a & b
        if dx and dy:  # no corner cutting
            ok &= free[max(0, dx) : k + min(0, dx), max(0, -dy) : k - max(0, dy)]
            ok &= free[max(0, -dx) : k - max(0, dx), max(0, dy) : k + min(0, dy)]
        rows.append(ia[ok]), cols.append(ib[ok]), w.append(np.full(ok.sum(), h * np.hypot(dx, dy)))
    ij = (np.concatenate(rows), np.concatenate(cols))
    graph = coo_matrix((np.concatenate(w), ij), shape=(k * k, k * k)).tocsr()
    node = lambda p: int(round((p[0] - h / 2) / h)) * k + int(round((p[1] - h / 2) / h))  # noqa: E731
    assert all(free.ravel()[node(p)] for p in (*starts, *ends))
    dist = dijkstra(graph, directed=False, indices=[node(p) for p in starts])
    return np.array([dist[i, node(e)] for i, e in enumerate(ends)])


def test_round_pillars_the_path_is_as_short_as_a_brute_force_grid_allows():
    a = area(obstacles=PILLARS)
    router = Router(a, M)
    walls = walls_of(a)
    rng = np.random.default_rng(1)
    # grid nodes clear of the grown pillars, in the pillars' shadows of one another
    cand = 10.0 + 20.0 * rng.integers(5, 245, (400, 2))
    free = shapely.distance(shapely.points(cand), walls) > 1.5 * M
    starts, ends = cand[free][:20], cand[free][20:40]
    grid = grid_lengths(starts, ends)
    bent = 0
    for s, e, g in zip(starts, ends, grid, strict=True):
        path = router.path(s, e)
        assert shapely.distance(shapely.LineString(path), walls) >= M - 1e-6
        got = length(path)
        assert np.hypot(*(e - s)) - 1e-9 <= got <= g + 1e-6  # no grid path is shorter
        assert got >= g / 1.0824 - 40.0  # an 8-connected path is at most 8.24 % longer
        bent += len(path) > 2
    assert bent >= 8  # most pairs go round a pillar


def test_the_next_waypoint_is_always_seen_from_the_body():
    a = area(obstacles=PILLARS)
    router = Router(a, M)
    walls = walls_of(a)
    rng = np.random.default_rng(2)
    r, dest = rng.uniform(0, S, (600, 2)), rng.uniform(0, S, (600, 2))
    keep = (shapely.distance(shapely.points(r), walls) > M + 1e-6) & (
        shapely.distance(shapely.points(dest), walls) > M + 1e-6
    )
    r, dest = r[keep], dest[keep]
    got = router.steer(r, dest)
    lines = shapely.linestrings(np.stack((r, got), axis=1))
    assert (shapely.distance(lines, walls) >= M - 1e-6).all()
    turned = (got != dest).any(1)
    assert turned.sum() > 50
    # and it is the first corner of the whole path
    for i in np.flatnonzero(turned)[:20]:
        assert router.path(r[i], dest[i])[1].tolist() == got[i].tolist()


def test_at_a_corner_it_steers_for_the_next_one_whichever_way_round():
    """A body on a corner ties that corner (0 away) with the next; it takes the next."""
    router = Router(area(obstacles=PILLARS[4:5]), M)  # one pillar in the middle
    lo, hi = 2300.0 - M, 2700.0 + M
    for start, end, nxt in (
        ((lo, lo), (hi + 200.0, hi + 10.0), (hi, lo)),
        ((lo, lo), (hi + 10.0, hi + 200.0), (lo, hi)),
        ((hi, hi), (lo - 200.0, lo - 10.0), (lo, hi)),
        ((hi, hi), (lo - 10.0, lo - 200.0), (hi, lo)),
    ):
        got = router.steer(np.array([start]), np.array([end]))[0]
        assert np.abs(got - nxt).max() < 1e-9, (start, end, got)


def test_routing_is_deterministic():
    a = area(obstacles=PILLARS)
    rng = np.random.default_rng(3)
    r, dest = rng.uniform(0, S, (300, 2)), rng.uniform(0, S, (300, 2))
    first = Router(a, M).steer(r, dest)
    again = Router(a, M)
    assert again.steer(r, dest).tobytes() == first.tobytes()
    assert again.steer(r, dest).tobytes() == first.tobytes()  # from its cache


def test_a_line_entering_a_pillar_through_its_corners_is_blocked():
    """Round numbers put a body on a pillar's diagonal: the line meets no edge inside."""
    a = area(obstacles=PILLARS[4:5])
    router = Router(a, M)
    r, dest = np.array([[1000.0, 1000.0]]), np.array([[4000.0, 4000.0]])  # (2220, 2220) ...
    got = router.steer(r, dest)
    assert got.tolist() in ([[2780.0, 2220.0]], [[2220.0, 2780.0]])
    path = router.path(r[0], dest[0])
    assert shapely.distance(shapely.LineString(path), walls_of(a)) >= M - 1e-6


def test_of_two_corners_in_line_it_steers_for_the_farther():
    """On the line of a grown pillar's edge, both its corners start equally short paths:
    where both are seen, it takes the farther. (From some sides the far corner counts as
    hidden by the vertex rule of ``Router.clear``, a graze: the near one, as short.)"""
    router = Router(area(obstacles=PILLARS[4:5]), M)
    lo, hi = 2300.0 - M, 2700.0 + M
    got = router.steer(np.array([[hi, 1500.0]]), np.array([[2500.0, 3000.0]]))
    assert got.tolist() == [[hi, hi]]  # (the two costs are the same double)
    for start, end in (((1500.0, lo), (3000.0, 2500.0)), ((3500.0, lo), (2000.0, 2500.0))):
        got = router.steer(np.array([start]), np.array([end]))
        assert got.tolist() == [[hi, lo]]


def ways_round(p, d, lo, hi):
    """The lengths of the two ways from ``p`` below a grown pillar [lo, hi]^2 to ``d`` above
    it, by its lower-left and lower-right corners (each then up its side): by hand."""
    left = np.hypot(*(p - (lo, lo))) + (hi - lo) + np.hypot(*(d - (lo, hi)))
    right = np.hypot(*(p - (hi, lo))) + (hi - lo) + np.hypot(*(d - (hi, hi)))
    return left, right


def corner_index(router, xy):
    return int(np.flatnonzero(np.abs(router.corners - xy).max(1) < 1e-9)[0])


def test_a_held_corner_is_kept_until_the_other_way_is_shorter_by_the_hold():
    """A body pushed across the line where the two ways round a pillar are equally long
    keeps the side it steered for while that way is at most ``hold`` longer; beyond, or
    without a hold, it takes the shortest."""
    router = Router(area(obstacles=PILLARS[4:5]), M)
    lo, hi = 2300.0 - M, 2700.0 + M
    left, right = corner_index(router, (lo, lo)), corner_index(router, (hi, lo))
    d = np.array([2500.0, 4500.0])
    for x in (2510.0, 2600.0, 2700.0):
        p = np.array([x, 200.0])
        way_left, way_right = ways_round(p, d, lo, hi)
        gap = way_left - way_right
        assert gap > 0  # right of the middle: the right way is the shorter
        r, dest, was_left = p[None], d[None], np.array([left])
        assert router.choose(r, dest).tolist() == [right]
        assert router.choose(r, dest, np.array([right]), 2 * gap).tolist() == [right]
        assert router.choose(r, dest, was_left, 2 * gap).tolist() == [left]
        assert router.choose(r, dest, was_left, gap / 2).tolist() == [right]
        assert router.choose(r, dest, was_left, 0.0).tolist() == [right]
        got = router.steer(r, dest, was_left, 2 * gap)
        assert got.tolist() == [[lo, lo]]


def test_a_held_corner_is_let_go_when_passed_hidden_or_near():
    """Past its corner (the shortest path's first corner is the one after it), with the
    corner out of sight, or closer to it than the hold, a body takes the shortest way."""
    router = Router(area(obstacles=PILLARS[4:5]), M)
    lo, hi = 2300.0 - M, 2700.0 + M
    hold = 260.0
    low_left, up_left = corner_index(router, (lo, lo)), corner_index(router, (lo, hi))
    low_right, up_right = corner_index(router, (hi, lo)), corner_index(router, (hi, hi))
    # far below right, bound for the upper left: the lower-left corner is in sight, and
    # the lower-right one lies nearly on the way there, the corner before it on its path
    p, d = np.array([[4178.0, 1409.0]]), np.array([[1076.0, 3197.0]])
    assert router.choose(p, d).tolist() == [low_left]
    assert router.after(low_right, d[0]) == low_left
    far = float(np.hypot(*(p[0] - (hi, lo))))
    longer = far + (hi - lo) - float(np.hypot(*(p[0] - (lo, lo))))  # by hand
    assert far > hold and 0.0 < longer <= hold  # kept, were it not the one before
    assert router.choose(p, d, np.array([low_right]), hold).tolist() == [low_left]
    # left of the pillar, bound for its right: the upper-right corner is hidden behind it
    d = np.array([[3100.0, 2500.0]])
    far = np.array([[1500.0, 2500.0]])
    assert not router.sees(router.into(far - router.free.origin))[0, up_right]
    shortest = router.choose(far, d).tolist()
    assert shortest in ([low_left], [up_left])
    assert router.choose(far, d, np.array([up_right]), 10 * hold).tolist() == shortest
    # closer than the hold to the held corner, which is not the shortest way's: let go
    router = Router(area(obstacles=PILLARS), M)
    p, d = np.array([1534.0, 2804.0]), np.array([3977.0, 2206.0])
    shortest = int(router.choose(p[None], d[None])[0])
    held = int(np.argmin(np.hypot(*(router.corners - p).T)))  # the nearest corner
    near = float(np.hypot(*(router.corners[held] - p)))
    longer = near + length(router.path(router.corners[held], d)) - length(router.path(p, d))
    assert held != shortest and router.after(held, d) != shortest  # not passed
    seen = router.sees(router.into(p[None] - router.free.origin))[0, held]
    assert seen and 0.0 < longer <= hold and near < hold  # kept, were it not so near
    assert router.choose(p[None], d[None], np.array([held]), hold).tolist() == [shortest]
