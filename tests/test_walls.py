"""Contacts of rectangles with walls against shapely, and the walls' tallies on scripted
trajectories (expectations written out by hand)."""

import json

import numpy as np
import shapely

from bridge.core.area import Area
from bridge.core.config import WorldConfig
from bridge.model.walls import WallContacts, rectangles_touch_walls

SQUARE = ((0.0, 0.0), (1000.0, 0.0), (1000.0, 1000.0), (0.0, 1000.0))
PILLAR = ((400.0, 400.0), (600.0, 400.0), (600.0, 600.0), (400.0, 600.0))


def rectangle(c, h, length, width):
    """The rectangle's corners, built without the separating-axis test."""
    h = np.asarray(h) / np.hypot(*h)
    p = np.array([-h[1], h[0]])
    return shapely.Polygon(
        [
            c + sl * 0.5 * length * h + sw * 0.5 * width * p
            for sl, sw in ((1, 1), (1, -1), (-1, -1), (-1, 1))
        ]
    )


def test_the_overlap_test_matches_shapely_on_random_cases():
    rng = np.random.default_rng(0)
    n, w = 60, 50
    c = rng.uniform(0, 100, (n, 2))
    angle = rng.uniform(0, 2 * np.pi, n)
    h = np.stack((np.cos(angle), np.sin(angle)), axis=1)
    length, width = rng.uniform(5, 30, n), rng.uniform(2, 15, n)
    segments = np.concatenate((rng.uniform(0, 100, (w, 2)), rng.uniform(0, 100, (w, 2))), axis=1)
    segments[:10, 2:] = segments[:10, :2] + rng.uniform(-3, 3, (10, 2))  # short ones
    got = rectangles_touch_walls(c, h, length, width, segments)
    lines = shapely.linestrings(segments.reshape(-1, 2, 2))
    for i in range(n):
        want = shapely.intersects(rectangle(c[i], h[i], length[i], width[i]), lines)
        assert (got[i] == want).all(), i
    assert 100 < got.sum() < n * w - 100  # both answers well represented


def test_a_segment_inside_a_rectangle_touches_it_and_one_along_its_edge_does_not():
    c, h = np.array([[0.0, 0.0]]), np.array([[1.0, 0.0]])  # length 4 along x, width 2
    segments = np.array(
        [
            [-0.5, 0.2, 0.5, -0.2],  # wholly inside
            [-5.0, 1.0, 5.0, 1.0],  # along the long edge y = 1: touching only
            [2.0, -3.0, 2.0, 3.0],  # along the short edge x = 2
            [2.0, 1.0, 3.0, 2.0],  # from the corner outwards
            [-5.0, 0.999, 5.0, 0.999],  # just inside
            [3.0, 3.0, 3.0, 3.0],  # a point, outside
            [0.0, 0.0, 0.0, 0.0],  # a point, inside
        ]
    )
    got = rectangles_touch_walls(c, h, 4.0, 2.0, segments)[0]
    assert got.tolist() == [True, False, False, False, True, False, True]
    rotated = rectangles_touch_walls([[0.0, 0.0]], [[0.0, 1.0]], 4.0, 2.0, segments)[0]
    assert rotated.tolist() == [True, True, False, False, True, False, True]  # now 2 x 4


def tally(walls=True):
    return WallContacts(Area.of(WorldConfig(polygon=SQUARE, obstacles=(PILLAR,), walls=walls)))


def test_events_count_starts_of_touching_and_steps_count_every_step():
    t = tally()
    h = np.array([[1.0, 0.0], [1.0, 0.0]])
    # car 7 drives into the pillar's west face (x = 400) and back; car 9 stays clear
    xs = [300.0, 340.0, 355.0, 358.0, 340.0, 360.0, 300.0]  # length 100: front at x + 50
    touching = []
    for x in xs:
        now = t.update(np.array([7, 9]), np.array([[x, 500.0], [100.0, 100.0]]), h, 100.0, 40.0)
        touching.append(now.tolist())
    assert [a for a, _ in touching] == [False, False, True, True, False, True, False]
    assert not any(b for _, b in touching)
    assert t.summary() == {
        "wall_contact_events": 2,
        "wall_contact_steps": 3,
        "steps_outside_area": 0,
    }


def test_steps_outside_the_area_count_the_polygon_and_the_obstacles():
    t = tally(walls=False)  # the boundary is no wall: leaving it is no contact
    h = np.array([[0.0, 1.0]])
    for r in ([500.0, 950.0], [500.0, 1100.0], [500.0, 1200.0], [500.0, 500.0], [100.0, 100.0]):
        t.update(["a"], np.array([r]), h, 10.0, 4.0)
    # outside at 1100 and 1200, inside the pillar at (500, 500) (whose walls it does not touch)
    assert t.summary() == {
        "wall_contact_events": 0,
        "wall_contact_steps": 0,
        "steps_outside_area": 3,
    }
    walled = tally(walls=True)
    walled.update(["a"], np.array([[500.0, 998.0]]), h, 10.0, 4.0)  # crossing y = 1000
    assert walled.summary()["wall_contact_steps"] == 1


def test_state_restores_through_json_and_counting_goes_on():
    t = tally()
    h = np.array([[1.0, 0.0]])
    t.update(["car.0"], np.array([[398.0, 500.0]]), h, 100.0, 40.0)
    again = tally()
    again.restore(json.loads(json.dumps(t.state())))
    for x in (398.0, 300.0, 398.0):  # still touching (no new event), free, a new event
        t.update(["car.0"], np.array([[x, 500.0]]), h, 100.0, 40.0)
        again.update(["car.0"], np.array([[x, 500.0]]), h, 100.0, 40.0)
    assert (
        again.summary()
        == t.summary()
        == {
            "wall_contact_events": 2,
            "wall_contact_steps": 3,
            "steps_outside_area": 0,
        }
    )
