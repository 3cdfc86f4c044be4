"""The ``orca`` policy: Optimal Reciprocal Collision Avoidance through ``pyrvo`` (RVO2's C++).

The only module that imports ``pyrvo``. Each step builds a fresh RVO2 simulator from the
snapshot at t: the policy's bodies as agents with their velocity and a preferred velocity
at cruising speed towards their destination; every other body (other policies' cars,
SUMO vehicles, persons) as an agent of its own half-diagonal radius whose preferred
velocity is its current one. One ``doStep`` gives the policy's new velocities; the loop's
one integration rule for the baselines moves them (explicit Euler, which is what RVO2
does itself). Nothing is carried between steps, so a run is deterministic and a
checkpoint resumes it exactly. ORCA shares the avoidance effort with every agent it sees,
including bodies that will not take their half: against those it is not guaranteed to be
collision-free.

Units: RVO2 takes the model's units as they are (lengths in model units, time in model
time, ``set_time_step(eps)``). Defaults (``bridge.policies.registry.ORCA_PARAMS``): radius =
half the
car's diagonal (147.6 for 260 x 140), max speed = the learned car's top speed 0.804 v_max,
preferred speed = its free cruising speed 0.5636 v_max, time horizon 100, neighbour
distance 2000, 10 neighbours, no perturbation (``orca.perturb`` = 1e-4 adds RVO2's Circle
example's random nudge of the preferred velocity, seeded by (seed, step)).

Walls (``config.world``'s :class:`~bridge.core.area.Area`): every obstacle is an RVO2
obstacle, its vertices counter-clockwise, and with ``WorldConfig.walls`` the driving
polygon's boundary is one more, its vertices clockwise (RVO2's "negative" obstacle, which
keeps agents inside it: ``RVOSimulator::addObstacle``'s note). Obstacles are felt over
their own time horizon ``orca.time_horizon_obst``. The vertex lists are made once, at
construction; each step adds only the polygons whose bounding box is within an agent's
obstacle reach (RVO2 looks no farther: ``time_horizon_obst * max_speed + radius``) of one of
the policy's bodies (the other bodies' new velocities are dropped), because
``processObstacles`` builds RVO2's obstacle k-d tree in time quadratic in the edges (65 us
for 40 edges, 35 ms for 1000, here). The result is a function of the snapshot alone, so a
run stays deterministic and resumable. No routing here: the loop's ``dest`` is already just
past the next corner of the body's route (:meth:`bridge.sim.goals.Goals.steer`).
"""

from __future__ import annotations

import math

import numpy as np
import pyrvo

from bridge.core import libm
from bridge.core.area import Area
from bridge.core.config import RunConfig
from bridge.core.world import Polygon
from bridge.policies.base import PolicyInput, PolicyOutput, baseline_output, per_body, towards


class OrcaPolicy:
    """ORCA with the ``orca.*`` parameters (see the module docstring).

    Args:
        eps: time step.
        params: every ``orca.*`` key resolved (``bridge.policies.registry.PolicySpec.resolve``).
        seed: the run's seed (the perturbation's stream).
        area: the driving area whose walls are RVO2 obstacles (None: no walls).
    """

    name = "orca"
    checked = ("v_next", "r_next")

    def __init__(
        self,
        eps: float,
        params: dict,
        seed: int = 0,
        area: Area | None = None,
        car_diagonal: float | None = None,
    ) -> None:
        self.eps, self.seed = eps, seed
        self.car_diagonal = car_diagonal  # the run's car's (orca.radius is for it)
        self.perturb = float(params["orca.perturb"])
        self.radius = float(params["orca.radius"])
        self.max_speed = float(params["orca.max_speed"])
        self.speed = float(params["orca.speed"])
        self.time_horizon = float(params["orca.time_horizon"])
        self.neighbour_distance = float(params["orca.neighbour_distance"])
        self.max_neighbours = int(params["orca.max_neighbours"])
        self.time_horizon_obst = float(params["orca.time_horizon_obst"])
        self.obstacles = obstacle_rings(area) if area is not None else []
        # each obstacle's bounding box [o, 2] (lowest, highest corner)
        boxes = [np.array(o) for o in self.obstacles]
        self.lo = np.array([b.min(0) for b in boxes]).reshape(-1, 2)
        self.hi = np.array([b.max(0) for b in boxes]).reshape(-1, 2)
        # RVO2's obstacle query range, and one unit for its float32 arithmetic
        self.reach = self.time_horizon_obst * self.max_speed + self.radius + 1.0

    @classmethod
    def from_config(cls, name: str, config: RunConfig, params: dict) -> OrcaPolicy:
        area = Area.of(config.world) if config.world.walled else None
        diagonal = math.hypot(config.world.car_length, config.world.car_width)
        return cls(config.model.eps, params, config.seed, area, diagonal)

    def simulator(self, inp: PolicyInput) -> pyrvo.RVOSimulator:
        """RVO2's simulator of the snapshot ``inp``, obstacles processed, not yet stepped
        (agents 0..n-1 are the policy's bodies, then every other body)."""
        sim = pyrvo.RVOSimulator()
        sim.set_time_step(self.eps)
        sim.set_agent_defaults(
            self.neighbour_distance,
            self.max_neighbours,
            self.time_horizon,
            self.time_horizon_obst,
            self.radius,
            self.max_speed,
        )
        own = self.radii(inp)
        near = self.near(inp.r, float(own.max(initial=self.radius)))
        for k in near:
            sim.add_obstacle(self.obstacles[k])
        if near:
            sim.process_obstacles()
        pref = towards(inp.r, inp.dest, self.speed, self.eps)
        if self.perturb > 0:
            # as RVO2's Circle example, against deadlock by symmetry; drawn from (seed,
            # step) so that a run stays deterministic and resumable
            rng = np.random.default_rng([self.seed, inp.step])
            angle = rng.uniform(0.0, 2.0 * np.pi, len(pref))
            size = rng.uniform(0.0, self.perturb * self.speed, len(pref))
            pref = pref + size[:, None] * libm.unit(angle)
        rows = zip(inp.r.tolist(), inp.v.tolist(), pref.tolist(), own.tolist(), strict=True)
        for p, v, u, rad in rows:
            k = sim.add_agent(tuple(p))
            if rad != self.radius:
                sim.set_agent_radius(k, rad)
            sim.set_agent_velocity(k, tuple(v))
            sim.set_agent_pref_velocity(k, tuple(u))
        radii = 0.5 * np.hypot(inp.others_length, inp.others_width)
        # a body faster than the policy's cars keeps its speed (max speed: its own)
        speeds = np.hypot(inp.others_v[:, 0], inp.others_v[:, 1])
        for p, v, rad, s in zip(
            inp.others_r.tolist(),
            inp.others_v.tolist(),
            radii.tolist(),
            speeds.tolist(),
            strict=True,
        ):
            k = sim.add_agent(tuple(p))
            sim.set_agent_radius(k, rad)
            sim.set_agent_max_speed(k, max(s, self.max_speed))
            sim.set_agent_velocity(k, tuple(v))
            sim.set_agent_pref_velocity(k, tuple(v))
        return sim

    def radii(self, inp: PolicyInput) -> np.ndarray:
        """The disc radius of each of the policy's bodies ``[n]``: ``orca.radius`` (given
        for the run's car) scaled by a body's own diagonal where its size differs."""
        if inp.length is None or self.car_diagonal is None:
            return np.full(len(inp.ids), self.radius)
        own = np.hypot(inp.length, inp.width)
        return per_body(self.radius, own, self.car_diagonal, len(inp.ids))

    def near(self, r: np.ndarray, radius: float | None = None) -> list[int]:
        """The obstacles (indices into ``self.obstacles``) whose bounding box is within the
        obstacle reach (:attr:`reach`, for a disc of ``radius``: default ``orca.radius``)
        of one of the points ``r [n, 2]`` (an enclosing boundary always: its box holds
        every point), a superset of those RVO2 would query."""
        if not self.obstacles or not len(r):
            return []
        reach = self.reach + max(0.0, (radius or self.radius) - self.radius)
        p = r[:, None, :]
        inside = (p >= self.lo - reach) & (p <= self.hi + reach)
        return np.flatnonzero(inside.all(axis=2).any(axis=0)).tolist()

    def velocities(self, inp: PolicyInput) -> np.ndarray:
        """ORCA's new velocities of the policy's bodies: ``[n, 2]``."""
        sim = self.simulator(inp)
        sim.do_step()
        out = np.empty((len(inp.ids), 2))
        for k in range(len(inp.ids)):
            u = sim.get_agent_velocity(k)
            out[k] = u.x, u.y
        return out

    def step(self, inp: PolicyInput) -> PolicyOutput:
        return baseline_output(inp, self.velocities(inp), self.eps)


def oriented(polygon: Polygon, counter_clockwise: bool) -> list[tuple[float, float]]:
    """A polygon's vertices as RVO2 takes them, in the orientation asked for (the sign of
    its :attr:`~bridge.core.world.Polygon.signed_area` says which one they have)."""
    v = polygon.vertices
    if (polygon.signed_area > 0) != counter_clockwise:
        v = v[::-1]
    return [(float(x), float(y)) for x, y in v]


def obstacle_rings(area: Area) -> list[list[tuple[float, float]]]:
    """RVO2's obstacles of an area: each hole counter-clockwise (a solid obstacle), then,
    when walled, the outer boundary clockwise (an enclosing one)."""
    rings = [oriented(h, counter_clockwise=True) for h in area.holes]
    if area.walled:
        rings.append(oriented(area.outer, counter_clockwise=False))
    return rings
