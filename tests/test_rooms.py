"""The walled benchmark worlds and the loop in them: every start and destination inside the
area, routes handed to every policy as the point it steers for, the walls' metrics, and an
exact resume. Expectations come from shapely and from the worlds' own definitions."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import shapely

from bridge.cli import main
from bridge.core.area import Area
from bridge.core.config import PolicyConfig, RunConfig, WorldConfig
from bridge.core.routing import Router
from bridge.policies.straight import StraightPolicy
from bridge.sim import rooms
from bridge.sim.goals import Goals
from bridge.sim.presets import BENCHMARKS, preset_run
from bridge.sim.standalone import kinematic_world

WALLED = ("doorway", "l-square", "pillars")


def _shape(walls: rooms.Walled):
    return shapely.Polygon(walls.polygon, holes=list(walls.obstacles))


@pytest.mark.parametrize("name", WALLED)
def test_every_start_and_destination_is_inside_the_area_and_clear_of_the_walls(name):
    p = BENCHMARKS[name]
    layout, _ = p.place(None, 0)
    free = _shape(p.walls)
    car = WorldConfig()
    half_diagonal = 0.5 * np.hypot(car.car_length, car.car_width)
    for pt in np.concatenate((layout.r, layout.dest)):
        point = shapely.Point(pt)
        assert free.contains(point)
        assert free.exterior.distance(point) > half_diagonal
        assert all(shapely.Polygon(h).distance(point) > half_diagonal for h in p.walls.obstacles)
    gaps = np.hypot(*(layout.r[:, None] - layout.r[None]).T)
    assert np.min(gaps[np.triu_indices(len(layout.r), 1)]) >= car.clearance


def test_the_doorway_is_two_car_widths_wide():
    walls, _ = rooms.doorway()
    poly = shapely.Polygon(walls.polygon)
    door = shapely.box(rooms.ROOM, 0, rooms.ROOM + rooms.WALL, rooms.ROOM) & poly
    assert door.area / rooms.WALL == pytest.approx(2 * WorldConfig().car_width)


def test_no_straight_line_reaches_a_destination_in_the_l_square_or_through_the_pillars():
    for name in ("l-square", "pillars"):
        p = BENCHMARKS[name]
        layout, _ = p.place(None, 0)
        free = _shape(p.walls)
        lines = [shapely.LineString([a, b]) for a, b in zip(layout.r, layout.dest, strict=True)]
        assert not any(free.contains(line) for line in lines), name


def run(name: str, policy: str, steps: int, out=None):
    cfg, init, _ = preset_run(name, RunConfig(steps=steps, policy=PolicyConfig(policy)))
    c = kinematic_world(cfg, initial=init, evaluate=True)
    recs = [c.step() for _ in range(steps)]
    return c, recs


def test_straight_cars_follow_the_route_round_the_corner_and_never_leave_the_area():
    c, recs = run("l-square", "straight", 7000)
    s = c.summary()
    assert s["arrivals"] == 10  # every car reached its destination round the corner
    assert s["steps_outside_area"] == 0
    free = _shape(BENCHMARKS["l-square"].walls)
    for rec in recs[::50]:
        assert all(free.contains(shapely.Point(p)) for p in rec.r)


def test_the_point_handed_to_the_policy_lies_just_past_the_route_s_first_corner(monkeypatch):
    seen = []
    step = StraightPolicy.step
    monkeypatch.setattr(
        StraightPolicy, "step", lambda self, inp: (seen.append(inp), step(self, inp))[1]
    )
    cfg, init, _ = preset_run("pillars", RunConfig(steps=1, policy=PolicyConfig("straight")))
    c = kinematic_world(cfg, initial=init)
    c.step()
    got = seen[0].dest
    free = _shape(BENCHMARKS["pillars"].walls)
    for a, q, d in zip(init.r, got, init.dest, strict=True):
        path = c.goals.router.path(a, d)
        corner = path[1]
        assert len(path) > 2  # the central pillar blocks every straight line
        assert free.contains(shapely.LineString([a, corner]))
        # two steps at v_max past the first corner, on the ray from the car through it
        np.testing.assert_allclose(q, corner + 2.0 * (corner - a) / np.hypot(*(corner - a)))
        assert free.contains(shapely.Point(q))


def test_without_routes_cars_hit_the_wall_and_the_metrics_count_what_shapely_sees(monkeypatch):
    monkeypatch.setattr(Goals, "steer", lambda self, ids, r, dest: dest)
    c, recs = run("doorway", "straight", 1400)  # (1300, 400) meets the wall at step ~1240
    s = c.summary()
    area = _shape(BENCHMARKS["doorway"].walls)
    touching = outside = 0
    for rec in recs:
        for p, h in zip(rec.r, rec.heading, strict=True):
            box = shapely.affinity.rotate(
                shapely.box(p[0] - 130, p[1] - 70, p[0] + 130, p[1] + 70),
                np.arctan2(h[1], h[0]),
                use_radians=True,
            )
            touching += box.intersects(area.exterior) and not box.touches(area.exterior)
            outside += not area.contains(shapely.Point(p))
    assert s["wall_contact_steps"] == touching > 0
    assert s["steps_outside_area"] == outside > 0
    assert 0 < s["wall_contact_events"] <= s["wall_contact_steps"]


def test_a_walled_run_resumes_exactly(tmp_path, monkeypatch):
    monkeypatch.setattr(Goals, "steer", lambda self, ids, r, dest: dest)  # to touch the wall
    base = ["kinematic", "--preset", "doorway", "--policy", "straight", "--quiet"]
    full, part = tmp_path / "full", tmp_path / "part"
    assert main([*base, "--steps", "1400", "--out", str(full)]) == 0
    assert main([*base, "--steps", "1300", "--checkpoint-every", "1300", "--out", str(part)]) == 0
    resume = ["kinematic", "--resume", str(part / "checkpoint-1300.npz"), "--steps", "1400"]
    assert main([*resume, "--quiet"]) == 0
    a = json.loads((full / "summary.json").read_text())["metrics"]
    b = json.loads((part / "summary.json").read_text())["metrics"]
    assert a["wall_contact_events"] > 0 and a["steps_outside_area"] > 0
    for k in ("wall_contact_events", "wall_contact_steps", "steps_outside_area"):
        assert a[k] == b[k], k


def test_goals_hold_each_body_s_corner_until_it_arrives_or_leaves():
    """``Goals.steer`` hands the router each body's corner of the step before (by id, in
    whatever order the bodies come) and forgets it when the body arrives or leaves."""
    w = BENCHMARKS["pillars"].walls
    area = Area.of(WorldConfig(polygon=w.polygon, obstacles=w.obstacles, walls=True))
    goals = Goals(area, Router(area, 98.0), past=0.0, hold=260.0)
    router = goals.router
    r = np.array([[2010.0, 1500.0], [1990.0, 1500.0]])  # below the central pillar's middle
    dest = np.array([[2000.0, 2600.0], [2000.0, 2600.0]])
    first = goals.steer(["a", "b"], r, dest)
    assert set(goals.corners) == {"a", "b"}
    # pushed across the middle, each keeps its side; a body without a hold does not
    swapped = r[::-1].copy()
    again = goals.steer(["a", "b"], swapped, dest)
    np.testing.assert_array_equal(again, first)
    assert not np.array_equal(router.steer(swapped, dest), first)
    np.testing.assert_array_equal(goals.steer(["b", "a"], r, dest), first[::-1])
    arrived = np.array([True, False])
    goals.after_arrivals(["a", "b"], [0, 1], arrived, dest.copy(), np.random.default_rng(0))
    assert set(goals.corners) == {"b"}
    goals.forget(["b"])
    assert goals.corners == {}


def test_a_run_holding_its_corners_resumes_exactly(tmp_path):
    """The corner each car holds (``route_hold``) is in the checkpoint: the resumed run's
    trace is the uninterrupted one's, bit for bit, where the hold changed where the cars
    went (the same run routed without one differs)."""
    base = ["kinematic", "--preset", "pillars", "--variant", "walled", "--seed", "3"]
    base += ["--quiet", "--set", "route_hold=260"]
    full, part, free = tmp_path / "full", tmp_path / "part", tmp_path / "free"
    # (at step 2000 of seed 3 a car holds a corner that is not its shortest way's)
    assert main([*base, "--steps", "2100", "--out", str(full)]) == 0
    assert main([*base, "--steps", "2000", "--checkpoint-every", "2000", "--out", str(part)]) == 0
    resume = ["kinematic", "--resume", str(part / "checkpoint-2000.npz"), "--steps", "2100"]
    assert main([*resume, "--quiet"]) == 0
    free_run = [*base[:-1], "route_hold=0", "--steps", "2100", "--out", str(free)]
    assert main(free_run) == 0
    a, b, c = (pd.read_parquet(p / "trace.parquet") for p in (full, part, free))
    assert a.equals(b)
    assert not a.equals(c)


def test_an_unwalled_world_builds_no_router_and_counts_no_walls():
    cfg = RunConfig(world=WorldConfig(n=3, polygon=((0, 0), (3000, 0), (0, 3000), (1000, 1000))))
    c = kinematic_world(cfg)
    assert c.goals.router is None and c.walls is None
    assert "wall_contact_events" not in c.summary()
    walled = RunConfig(world=WorldConfig(n=3, polygon=cfg.world.polygon, walls=True))
    assert kinematic_world(walled).goals.router is not None
    assert Area.of(walled.world).segments.shape == (4, 4)


def test_random_spawns_and_destinations_keep_half_a_diagonal_from_every_wall():
    walls = BENCHMARKS["pillars"].walls
    world = WorldConfig(n=40, polygon=walls.polygon, obstacles=walls.obstacles, walls=True)
    c = kinematic_world(RunConfig(world=world, seed=3, steps=1))
    rec = c.step()
    shape = _shape(walls)
    keep = 0.5 * np.hypot(world.car_length, world.car_width)
    for p in np.concatenate((rec.r, rec.dest)):
        assert shape.boundary.distance(shapely.Point(p)) >= keep
    assert c.summary()["wall_contact_events"] == 0
    # the area the metrics read is the whole one: a point near a wall is inside it
    near = np.array([[walls.polygon[0][0] + 10.0, 2000.0]])
    assert c.polygon.contains(near)[0] and not c.polygon.keeping(keep).contains(near)[0]


def test_the_walled_worlds_route_with_their_own_hold_unless_one_is_given(tmp_path):
    """doorway, l-square and pillars route every policy with a hold of one car length (the
    study's round 4); ``--set route_hold=0`` gives the shortest way's corner back; other
    worlds hold nothing."""
    for name in ("doorway", "l-square", "pillars"):
        assert preset_run(name, RunConfig())[0].world.route_hold == 260.0
        given = RunConfig(world=WorldConfig(route_hold=0.0))
        assert preset_run(name, given)[0].world.route_hold == 0.0
    assert preset_run("circle-12", RunConfig())[0].world.route_hold == 0.0
    # where nothing says, a walled world holds nothing
    square = ((0, 0), (3000, 0), (3000, 3000), (0, 3000))
    pillar = ((1400, 1400), (1600, 1400), (1600, 1600), (1400, 1600))
    world = WorldConfig(n=2, polygon=square, obstacles=(pillar,), walls=True)
    assert kinematic_world(RunConfig(world=world)).goals.hold == 0.0
    # the command line: the run's summary records the hold it routed with
    crossing = str(Path(__file__).resolve().parents[1] / "scenarios/crossing.sumocfg")
    pillars = ["--preset", "pillars"]
    cases = (
        ([*pillars], 260.0),
        ([*pillars, "--set", "route_hold=0"], 0.0),
        ([*pillars, "--policy", "orca"], 260.0),
        (["--n", "3"], 0.0),  # the number it routed with, not "the world's own"
        (["--scenario", crossing], 0.0),
    )
    for k, (extra, hold) in enumerate(cases):
        out = tmp_path / f"run{k}"
        argv = ["kinematic", "--steps", "2", "--quiet", *extra]
        assert main([*argv, "--out", str(out)]) == 0
        summary = json.loads((out / "summary.json").read_text())
        assert summary["config"]["world"]["route_hold"] == hold
