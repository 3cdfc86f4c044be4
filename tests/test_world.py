import numpy as np
import pytest

from bridge.core.errors import ConfigError
from bridge.core.world import Polygon, SpawnGrid, draw_heading, draw_spawn, draw_spawns


def test_square_contains_and_area():
    p = Polygon.from_points([(0, 0), (10, 0), (10, 10), (0, 10)])
    assert p.area == 100
    inside = p.contains(np.array([[5, 5], [-1, 5], [11, 5], [5, 10.5]]))
    assert inside.tolist() == [True, False, False, False]


def test_sampling_is_uniform_inside_a_concave_polygon():
    # an L shape: area 3 (three unit squares)
    p = Polygon.from_points([(0, 0), (2, 0), (2, 1), (1, 1), (1, 2), (0, 2)])
    rng = np.random.default_rng(0)
    pts = np.array([p.sample(rng) for _ in range(6000)])
    assert p.contains(pts).all()
    in_notch = (pts[:, 0] > 1) & (pts[:, 1] > 1)
    assert not in_notch.any()
    quarter = ((pts[:, 0] < 1) & (pts[:, 1] < 1)).mean()
    assert abs(quarter - 1 / 3) < 0.03


@pytest.mark.parametrize(
    "pts, msg",
    [
        ([(0, 0), (1, 1)], "polygon needs at least 3 points, got 2"),
        ([(0, 0), (1, 1), (2, 2)], "polygon has zero area"),
    ],
)
def test_degenerate_polygons_are_rejected(pts, msg):
    with pytest.raises(ConfigError) as e:
        Polygon.from_points(pts)
    assert str(e.value) == msg


def test_spawn_never_closer_than_clearance():
    p = Polygon.from_points([(0, 0), (5000, 0), (5000, 5000), (0, 5000)])
    rng = np.random.default_rng(1)
    grid = SpawnGrid(np.zeros((0, 2)), 260.0)
    occ = np.array([draw_spawn(p, rng, grid) for _ in range(200)])
    d = np.hypot(*(occ[:, None] - occ[None]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    assert d.min() >= 260.0


def test_crowded_polygon_gives_a_clear_error():
    p = Polygon.from_points([(0, 0), (100, 0), (100, 100), (0, 100)])
    rng = np.random.default_rng(0)
    grid = SpawnGrid(np.zeros((0, 2)), 260.0)
    with pytest.raises(ConfigError, match="from 1 others: the polygon is too small"):
        for _ in range(10):
            draw_spawn(p, rng, grid)


def test_grid_check_equals_a_full_scan():
    rng = np.random.default_rng(2)
    occ = rng.uniform(0, 3000, (400, 2))
    grid = SpawnGrid(occ, 260.0)
    for p in rng.uniform(-100, 3100, (2000, 2)):
        assert grid.clear_of(p) == (np.min(np.hypot(*(occ - p).T)) >= 260.0)


@pytest.mark.parametrize(
    "points, clearance, count, before",
    [
        ([(0, 0), (5000, 0), (5000, 5000), (0, 5000)], 260.0, 150, 0),  # clearance rejections
        ([(0, 0), (2, 0), (2, 1), (1, 1), (1, 2), (0, 2)], 0.01, 200, 1),  # L: outside ones
        ([(0, 0), (3000, 0), (0, 3000)], 200.0, 60, 3),
    ],
)
def test_batched_spawns_are_the_one_by_one_draws_and_leave_the_stream_alike(
    points, clearance, count, before
):
    """``before``: doubles taken from the stream first, so candidates start at odd offsets."""
    poly = Polygon.from_points(points)
    one, batch = np.random.default_rng(7), np.random.default_rng(7)
    one.random(before), batch.random(before)
    occupied = np.array([[points[0][0], points[0][1]]], float)
    g1, g2 = SpawnGrid(occupied, clearance), SpawnGrid(occupied, clearance)
    want = [(draw_spawn(poly, one, g1), draw_heading(one), poly.sample(one)) for _ in range(count)]
    got = draw_spawns(poly, batch, g2, count)
    for k, name in enumerate(("spawns", "headings", "destinations")):
        expected = np.array([w[k] for w in want])
        assert got[k].tobytes() == expected.tobytes(), name
    assert batch.bit_generator.state == one.bit_generator.state
    assert batch.random() == one.random()


def test_batched_spawns_say_when_the_polygon_is_full():
    p = Polygon.from_points([(0, 0), (100, 0), (100, 100), (0, 100)])
    grid = SpawnGrid(np.zeros((0, 2)), 260.0)
    with pytest.raises(ConfigError, match="from 1 others: the polygon is too small"):
        draw_spawns(p, np.random.default_rng(0), grid, 2)
