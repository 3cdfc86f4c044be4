"""The driving area with holes: containment, sampling, walls and the obstacles' checks,
each against an independent reference (shapely, or the plain polygon)."""

import numpy as np
import pytest
import shapely

from bridge.core.area import Area, edges
from bridge.core.config import WorldConfig
from bridge.core.errors import ConfigError
from bridge.core.world import Polygon, SpawnGrid, draw_spawns

SQUARE = ((0.0, 0.0), (5000.0, 0.0), (5000.0, 5000.0), (0.0, 5000.0))
L_SHAPE = ((0.0, 0.0), (5000.0, 0.0), (5000.0, 2000.0), (2000.0, 2000.0), (2000.0, 5000.0))
PILLAR = ((1000.0, 1000.0), (1800.0, 1000.0), (1800.0, 1800.0), (1000.0, 1800.0))
TRIANGLE = ((3000.0, 3000.0), (4500.0, 3200.0), (3300.0, 4400.0))  # clockwise or not: both


def square_with_holes(walls=False):
    return Area.of(WorldConfig(polygon=SQUARE, obstacles=(PILLAR, TRIANGLE), walls=walls))


def test_contains_with_holes_matches_shapely():
    area = square_with_holes()
    ref = shapely.Polygon(SQUARE, holes=[PILLAR, TRIANGLE])
    pts = np.random.default_rng(3).uniform(-500, 5500, (20000, 2))
    expected = shapely.contains_xy(ref, pts[:, 0], pts[:, 1])
    assert (area.contains(pts) == expected).all()
    assert expected.sum() > 1000 and (~expected).sum() > 1000
    assert area.area == pytest.approx(ref.area, rel=1e-12)


def test_an_l_shaped_area_contains_what_shapely_says():
    area = Area.of(WorldConfig(polygon=L_SHAPE))
    pts = np.random.default_rng(4).uniform(-100, 5100, (5000, 2))
    ref = shapely.Polygon(L_SHAPE)
    assert (area.contains(pts) == shapely.contains_xy(ref, pts[:, 0], pts[:, 1])).all()


def test_sampling_never_lands_in_a_hole():
    area = square_with_holes()
    rng = np.random.default_rng(5)
    pts = np.array([area.sample(rng) for _ in range(4000)])
    ref = shapely.Polygon(SQUARE, holes=[PILLAR, TRIANGLE])
    assert shapely.contains_xy(ref, pts[:, 0], pts[:, 1]).all()
    # uniform over what is left: the share in the pillar's column of the square
    column = (pts[:, 0] > 1000) & (pts[:, 0] < 1800)
    share = (ref & shapely.box(1000, 0, 1800, 5000)).area / ref.area
    assert abs(column.mean() - share) < 0.02


def test_without_holes_sampling_draws_what_the_polygon_draws():
    poly = Polygon.from_points(L_SHAPE)
    area = Area.of(WorldConfig(polygon=L_SHAPE))
    a, b = np.random.default_rng(6), np.random.default_rng(6)
    got = np.array([area.sample(a) for _ in range(300)])
    want = np.array([poly.sample(b) for _ in range(300)])
    assert got.tobytes() == want.tobytes()
    assert a.bit_generator.state == b.bit_generator.state  # the same doubles used


def test_segments_are_the_walls_in_order():
    no_wall = square_with_holes(walls=False)
    walled = square_with_holes(walls=True)
    pillar_rows = [(*PILLAR[k], *PILLAR[(k + 1) % 4]) for k in range(4)]
    triangle_rows = [(*TRIANGLE[k], *TRIANGLE[(k + 1) % 3]) for k in range(3)]
    square_rows = [(*SQUARE[k], *SQUARE[(k + 1) % 4]) for k in range(4)]
    assert no_wall.segments.tolist() == [list(r) for r in pillar_rows + triangle_rows]
    assert walled.segments.tolist() == [list(r) for r in square_rows + pillar_rows + triangle_rows]
    assert Area.of(WorldConfig(polygon=SQUARE)).segments.shape == (0, 4)
    assert edges(np.array(TRIANGLE)).shape == (3, 4)


def test_a_sumo_style_closed_obstacle_is_taken_open():
    closed = (*PILLAR, PILLAR[0])  # SUMO repeats the first point at the end
    area = Area.of(WorldConfig(polygon=SQUARE, obstacles=(closed,)))
    assert len(area.segments) == 4


@pytest.mark.parametrize(
    "obstacles, names, message",
    [
        (
            (PILLAR, ((4000.0, 4000.0), (6000.0, 4000.0), (6000.0, 4500.0))),
            None,
            "obstacle 1 does not lie inside the driving polygon",
        ),
        (
            (((2500.0, 2500.0), (3000.0, 2500.0), (3000.0, 3000.0)),),
            ("poly 'kiosk'",),
            "poly 'kiosk' does not lie inside the driving polygon",  # in the notch of the L
        ),
        (
            (PILLAR, ((1500.0, 1500.0), (2500.0, 1500.0), (2500.0, 2500.0))),
            None,
            "obstacle 0 overlaps obstacle 1: obstacles must not overlap",
        ),
        (
            (((100.0, 100.0), (600.0, 100.0), (100.0, 300.0), (200.0, 300.0)),),
            None,
            "obstacle 0 crosses itself: give a simple polygon",
        ),
        ((((1.0, 1.0), (2.0, 2.0)),), None, "obstacle 0 needs at least 3 points, got 2"),
    ],
)
def test_bad_obstacles_are_named(obstacles, names, message):
    polygon = L_SHAPE if names else SQUARE
    with pytest.raises(ConfigError) as e:
        Area.of(WorldConfig(polygon=polygon, obstacles=obstacles), names=names)
    assert str(e.value) == message


def test_touching_obstacles_and_a_wall_against_the_boundary_are_accepted():
    beside = ((1800.0, 1000.0), (2600.0, 1000.0), (2600.0, 1800.0), (1800.0, 1800.0))
    against = ((0.0, 4000.0), (500.0, 4000.0), (500.0, 4200.0), (0.0, 4200.0))
    area = Area.of(WorldConfig(polygon=SQUARE, obstacles=(PILLAR, beside, against)))
    assert area.area == pytest.approx(5000.0**2 - 2 * 800.0**2 - 500.0 * 200.0)


def test_draw_spawns_in_an_area_never_spawns_or_aims_into_a_hole():
    area = square_with_holes()
    rng = np.random.default_rng(7)
    pos, _, dest = draw_spawns(area, rng, SpawnGrid(np.zeros((0, 2)), 260.0), 150)
    ref = shapely.Polygon(SQUARE, holes=[PILLAR, TRIANGLE])
    for pts in (pos, dest):
        assert shapely.contains_xy(ref, pts[:, 0], pts[:, 1]).all()


def test_draw_spawns_in_an_area_without_holes_equals_the_polygon():
    poly, area = Polygon.from_points(SQUARE), Area.of(WorldConfig(polygon=SQUARE))
    a, b = np.random.default_rng(8), np.random.default_rng(8)
    got = draw_spawns(area, a, SpawnGrid(np.zeros((0, 2)), 260.0), 40)
    want = draw_spawns(poly, b, SpawnGrid(np.zeros((0, 2)), 260.0), 40)
    assert all(g.tobytes() == w.tobytes() for g, w in zip(got, want, strict=True))
    assert a.bit_generator.state == b.bit_generator.state
