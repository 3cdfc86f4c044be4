"""The baselines with walls: ORCA's RVO2 obstacles (solid ones and an enclosing boundary),
JuPedSim's walkable area with holes, ``straight`` following the destination it is given.

Every expectation is computed here with shapely, apart from the code under test."""

import math

import numpy as np
import pytest
import shapely

from bridge.core.config import RunConfig, WorldConfig
from bridge.policies import registry as P
from bridge.policies.base import CRUISE, PolicyInput

RADIUS = 0.5 * math.hypot(260.0, 140.0)  # ORCA's default covering disc, 147.6
FIELD = ((-500.0, -1500.0), (2500.0, -1500.0), (2500.0, 1500.0), (-500.0, 1500.0))
# clockwise on purpose: the policy must orient it as RVO2 needs
PILLAR = ((800.0, -200.0), (800.0, 200.0), (1200.0, 200.0), (1200.0, -200.0))
SQUARE = ((0.0, 0.0), (3000.0, 0.0), (3000.0, 3000.0), (0.0, 3000.0))


def snapshot(step, r, v, heading, dest, others_r=None) -> PolicyInput:
    """A policy's input for bodies ``r [n, 2]`` with nobody else around (or, given
    ``others_r [m, 2]``, bodies of the car's size at rest there)."""
    n = len(r)
    dest = r if dest is None else dest
    o = np.zeros((0, 2)) if others_r is None else np.asarray(others_r, float)
    m = len(o)
    return PolicyInput(
        step,
        np.arange(n),
        r,
        v,
        heading,
        dest,
        np.zeros((n, 26, 28)),
        np.zeros((n, 26)),
        np.zeros((n, 24)),
        np.arange(n, n + m),
        o,
        np.zeros((m, 2)),
        np.tile([1.0, 0.0], (m, 1)),
        np.full(m, 260.0),
        np.full(m, 140.0),
    )


def build(policy, polygon=FIELD, obstacles=(), walls=False, **params):
    world = WorldConfig(polygon=polygon, obstacles=obstacles, walls=walls)
    return P.build(RunConfig(world=world, policy=P.policy_config(policy, params.items())))


def drive(policy, r, dest, steps):
    """The policy's bodies over ``steps`` steps from rest: positions ``[steps, n, 2]``."""
    r = np.asarray(r, float)
    dest = np.asarray(dest, float)
    v, heading = np.zeros_like(r), np.tile([1.0, 0.0], (len(r), 1))
    path = []
    for step in range(steps):
        out = policy.step(snapshot(step, r, v, heading, dest))
        r, v, heading = out.r_next, out.v_next, out.heading_next
        path.append(r)
    return np.array(path)


def test_orca_goes_round_a_pillar_it_would_drive_through():
    """A car at (0, 0) aimed at the pillar's far corner: its straight line crosses the
    pillar; with the pillar as an RVO2 obstacle neither its centre nor its covering disc
    ever enters it."""
    pillar = shapely.Polygon(PILLAR)
    start, corner = [[0.0, 0.0]], [[1200.0, 200.0]]
    free = drive(build("orca"), start, corner, 2500).reshape(-1, 2)
    assert shapely.contains_xy(pillar, free[:, 0], free[:, 1]).any()  # the test can fail
    walled = drive(build("orca", obstacles=(PILLAR,)), start, corner, 2500).reshape(-1, 2)
    centres = shapely.points(walled)
    assert not shapely.contains_xy(pillar, walled[:, 0], walled[:, 1]).any()
    # the disc: no point of the pillar closer to the centre than the radius (RVO2
    # computes in float32: a thousandth of a unit)
    assert shapely.distance(pillar, centres).min() > RADIUS - 1e-3
    assert walled[-1, 0] > 300.0  # it did drive up to the pillar


def test_an_enclosing_boundary_keeps_a_car_aimed_out_inside():
    square = shapely.Polygon(SQUARE)
    start = [[1500.0, 1500.0], [1000.0, 1000.0]]
    outside = [[6000.0, 1700.0], [-3000.0, -2000.0]]
    free = drive(build("orca", SQUARE), start, outside, 4000).reshape(-1, 2)
    assert not shapely.contains_xy(square, free[:, 0], free[:, 1]).all()
    kept = drive(build("orca", SQUARE, walls=True), start, outside, 4000).reshape(-1, 2)
    assert shapely.contains_xy(square, kept[:, 0], kept[:, 1]).all()
    to_wall = shapely.distance(square.exterior, shapely.points(kept))
    assert to_wall.min() > RADIUS - 1e-3
    # and they went as far as the wall lets them
    assert np.abs(kept[-2:] - [[3000.0 - RADIUS, 1500.0], [RADIUS, RADIUS]]).max() < 400.0


def rvo2_rings(sim) -> list[list[tuple[float, float]]]:
    """RVO2's obstacles read back, each the cycle of its linked vertices (processing
    splits some edges: the new vertices are linked in, numbered last)."""
    rings, seen = [], set()
    for k in range(sim.get_num_obstacle_vertices()):
        if k in seen:
            continue
        ring = [k]
        while sim.get_next_obstacle_vertex(ring[-1]) != k:
            ring.append(sim.get_next_obstacle_vertex(ring[-1]))
        seen.update(ring)
        rings.append([tuple(sim.get_obstacle_vertex(i).to_tuple()) for i in ring])
    return rings


def test_the_walls_reach_rvo2_oriented_as_it_needs():
    """The obstacles near a body and the boundary reach pyrvo, holes counter-clockwise and
    the boundary clockwise (read back from RVO2, orientation by shapely); a pillar out of
    every body's obstacle reach is left out; ``orca.time_horizon_obst`` is RVO2's."""
    far = ((2000.0, 1000.0), (2100.0, 1000.0), (2100.0, 1100.0), (2000.0, 1100.0))
    policy = build("orca", FIELD[::-1], (PILLAR, far), walls=True, **{"orca.time_horizon_obst": 37})
    inp = snapshot(0, np.array([[700.0, 0.0]]), np.zeros((1, 2)), np.array([[1.0, 0]]), None)
    sim = policy.simulator(inp)
    assert sim.get_agent_time_horizon_obst(0) == 37.0
    pillar, boundary = rvo2_rings(sim)  # the far pillar is out of reach
    assert sim.get_num_obstacle_vertices() >= 4 + 4
    assert shapely.Polygon(pillar).equals(shapely.Polygon(PILLAR))
    assert shapely.Polygon(boundary).equals(shapely.Polygon(FIELD))
    assert shapely.LinearRing(pillar).is_ccw and not shapely.LinearRing(boundary).is_ccw
    # a body near each pillar: both reach RVO2
    near_both = np.array([[700.0, 0.0], [2000.0, 900.0]])
    inp = snapshot(0, near_both, np.zeros((2, 2)), np.tile([1.0, 0], (2, 1)), None)
    rings = [shapely.Polygon(r) for r in rvo2_rings(policy.simulator(inp))]
    assert len(rings) == 3 and rings[1].equals(shapely.Polygon(far))


def test_leaving_out_far_obstacles_changes_no_velocity():
    """Bodies heading at pillars from all around: the velocities with only the obstacles
    near a body equal those with every obstacle."""
    rng = np.random.default_rng(5)
    pillars = tuple(
        ((x, y), (x + 300.0, y), (x + 300.0, y + 300.0), (x, y + 300.0))
        for x in (0.0, 1000.0, 2000.0)
        for y in (0.0, 1000.0, 2000.0)
    )
    plaza = ((-1000.0, -1000.0), (3300.0, -1000.0), (3300.0, 3300.0), (-1000.0, 3300.0))
    policy = build("orca", plaza, pillars, walls=True)
    centres = np.array([[x + 150.0, y + 150.0] for x in (0, 1000, 2000) for y in (0, 1000, 2000)])
    for trial in range(20):
        k = rng.integers(0, 9, 4)
        angle = rng.uniform(0, 2 * np.pi, 4)
        gap = rng.uniform(160.0, 400.0, 4)  # from the pillar's face, within and past reach
        unit = np.stack([np.cos(angle), np.sin(angle)], 1)
        r = centres[k] + (150.0 + gap)[:, None] * unit
        v = -CRUISE * unit  # heading at the pillar
        inp = snapshot(trial, r, v, -unit, centres[k] - 600.0 * unit)
        culled = policy.velocities(inp)
        reach, policy.reach = policy.reach, math.inf
        every = policy.velocities(inp)
        policy.reach = reach
        np.testing.assert_array_equal(culled, every)


def test_no_walls_is_todays_orca():
    policy = build("orca", obstacles=())
    assert policy.obstacles == [] and policy.near(np.zeros((3, 2))) == []
    inp = snapshot(0, np.zeros((1, 2)), np.zeros((1, 2)), np.array([[1.0, 0]]), None)
    assert policy.simulator(inp).get_num_obstacle_vertices() == 0


def test_straight_heads_at_the_destination_it_is_given_with_walls():
    policy = build("straight", SQUARE, (PILLAR,), walls=True)
    r, dest = np.array([[100.0, 100.0]]), np.array([[800.0, 200.0]])  # a route's corner
    out = policy.step(snapshot(0, r, np.zeros((1, 2)), np.array([[1.0, 0.0]]), dest))
    to = (dest - r) / np.hypot(*(dest - r).T)
    np.testing.assert_allclose(out.v_next, CRUISE * to, rtol=1e-12)


# JuPedSim: the plaza with one pillar in its middle; its agents cross it to the far side
PLAZA = ((0.0, 0.0), (4000.0, 0.0), (4000.0, 4000.0), (0.0, 4000.0))
HOLE = ((1600.0, 1600.0), (2400.0, 1600.0), (2400.0, 2400.0), (1600.0, 2400.0))
CROSSING = np.array([[1800.0, 1300.0], [2200.0, 2700.0]])  # passing each other, 400 apart
ACROSS = np.array([[1800.0, 3600.0], [2200.0, 400.0]])  # straight through the pillar


@pytest.mark.pedestrians
@pytest.mark.parametrize("name", ["collision-free-speed", "social-force"])
def test_jupedsim_agents_never_enter_a_hole(name):
    hole = shapely.Polygon(HOLE)
    free = drive(build(name, PLAZA, walls=True), CROSSING, ACROSS, 2000).reshape(-1, 2)
    assert shapely.contains_xy(hole, free[:, 0], free[:, 1]).any()  # the test can fail
    path = drive(build(name, PLAZA, (HOLE,), walls=True), CROSSING, ACROSS, 2000)
    flat = path.reshape(-1, 2)
    assert not shapely.contains_xy(hole, flat[:, 0], flat[:, 1]).any()
    assert np.abs(path[-1] - path[0]).max() > 100.0  # they moved


@pytest.mark.pedestrians
def test_jupedsim_walkable_area_is_the_polygon_less_its_holes():
    walled = build("collision-free-speed", PLAZA, (HOLE,), walls=True)
    want = shapely.Polygon(PLAZA, [HOLE])
    got = shapely.affinity.scale(walled.walkable, 500.0, 500.0, origin=(0, 0))
    assert got.equals(want)
    inside = np.array([[100.0, 100.0], [2000.0, 2000.0], [-10.0, 100.0]]) / 500.0
    assert walled._inside(inside).tolist() == [True, False, False]
    # obstacles without the boundary wall: the grown box less the holes
    box = build("collision-free-speed", PLAZA, (HOLE,))
    grown = shapely.Polygon([(-4000, -4000), (8000, -4000), (8000, 8000), (-4000, 8000)], [HOLE])
    assert shapely.affinity.scale(box.walkable, 500.0, 500.0, origin=(0, 0)).equals(grown)
    assert build("collision-free-speed", PLAZA).walkable is None  # today's list of corners


@pytest.mark.pedestrians
def test_jupedsim_admits_a_body_at_a_wall_and_gives_it_its_radius_back():
    """A body 50 units from the pillar (its radius: 130) is admitted with a smaller disc
    and has its own again once it has moved away; a ghost inside the hole is left out."""
    policy = build("collision-free-speed", PLAZA, (HOLE,), walls=True)
    r = np.array([[1550.0, 2000.0]])
    dest = np.array([[200.0, 2000.0]])
    v, heading = np.zeros((1, 2)), np.array([[1.0, 0.0]])
    inside_hole = [[2000.0, 2000.0]]
    out = policy.step(snapshot(0, r, v, heading, dest, inside_hole))
    agent = policy.sim.agent(policy.agents["0"])
    assert agent.model.radius < 50.0 / 500.0 and policy.ghosts == []
    for step in range(1, 400):
        out = policy.step(snapshot(step, out.r_next, out.v_next, out.heading_next, dest))
    assert out.r_next[0, 0] < 1400.0
    assert policy.sim.agent(policy.agents["0"]).model.radius == 130.0 / 500.0
    assert policy.shrunk == set()


@pytest.mark.pedestrians
def test_jupedsim_a_destination_inside_a_hole_fails_the_step_in_one_line():
    from bridge.core.errors import PolicyFailed

    policy = build("collision-free-speed", PLAZA, (HOLE,), walls=True)
    r, dest = np.array([[1000.0, 1000.0]]), np.array([[2000.0, 2000.0]])
    with pytest.raises(PolicyFailed, match="outside of accessible area"):
        policy.step(snapshot(0, r, np.zeros((1, 2)), np.array([[1.0, 0.0]]), dest))
