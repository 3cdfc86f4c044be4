"""JuPedSim's pedestrian models as policies: ``social-force``, ``collision-free-speed``,
``anticipation-velocity`` (``jupedsim`` 1.4, the simulator SUMO uses for pedestrians).

The only module that imports ``jupedsim``. JuPedSim works in metres and seconds and
refuses agent radii above 2 m, so it runs in a scaled frame:

- lengths: ``jps.scale`` model units per JuPedSim metre (default: the car is 0.52 m
  long, 500 for the paper's 260-unit car; the agent radius ``jps.radius``, half the car
  length, 130 there, becomes a 0.26 m pedestrian whatever the car's size; the car's
  covering disc, 147.6, would overlap neighbours of the paper's spawn, which keeps only one
  car length between centres, and JuPedSim refuses overlapping agents);
- time: one model step is ``speed / (scale * 1.2 m/s)`` seconds (9.39e-4 s at the
  defaults), so that the cruising speed ``jps.speed`` is JuPedSim's default pedestrian
  speed 1.2 m/s; the model parameters (time gaps, reaction times, force ranges) keep
  JuPedSim's defaults in that frame. One ``iterate`` per step, ``dt`` = that time.

Walkable area: the driving polygon's bounding box grown by its own size on every side (the
model's polygon does not confine cars; JuPedSim needs every agent inside its geometry);
with walls (``config.world``'s :class:`~bridge.core.area.Area`) the driving polygon itself
when its boundary is a wall (``WorldConfig.walls``), else that box, less every obstacle as
a hole (a shapely polygon with holes, in the scaled frame). JuPedSim refuses an agent
whose disc reaches a wall: with walls, a body admitted closer to one than ``jps.radius``
starts with a radius just under that distance and regains its own as it moves away.
Each body's target is its destination, set every step (a direct-steering stage). The
policy's bodies live in one JuPedSim simulation for the whole run (the models keep their
own state: velocities, orientations), so the loop's Euler rule holds by construction:
v(t + eps) = (JuPedSim's new position - r) / eps. Every other body is re-added each step
as a ghost agent at its position, walking on at its velocity, and removed the step after
(a ghost that would overlap an agent is left out: JuPedSim refuses it; so is one outside
the walkable area or inside a hole; one closer to a wall than its radius is shrunk to fit,
as an admitted body is). A body JuPedSim refuses or one outside the walkable area
(pushed off by JuPedSim's forces, or in SUMO a learner SUMO captured onto a lane and drove
off), or a destination outside it, ends the run as a failed policy step (status
``diverged``, outputs kept).
JuPedSim's state cannot be saved, so these policies refuse ``--resume``.
"""

from __future__ import annotations

import jupedsim as jps
import numpy as np
import shapely

from bridge.core.area import Area
from bridge.core.config import RunConfig
from bridge.core.errors import ConfigError, PolicyFailed
from bridge.policies.base import PolicyInput, PolicyOutput, baseline_output, per_body

PEDESTRIAN_SPEED = 1.2  # m/s, JuPedSim's default desired speed
MAX_RADIUS = 2.0  # m, JuPedSim refuses larger agents
#: the share of its distance to the nearest wall that a body's radius may take (JuPedSim
#: refuses a disc that reaches a wall)
WALL_FIT = 0.99


def _model(name: str, seed: int):
    if name == "social-force":
        return jps.SocialForceModel()
    if name == "collision-free-speed":
        return jps.CollisionFreeSpeedModel()
    if name == "anticipation-velocity":
        return jps.AnticipationVelocityModel(rng_seed=seed)
    raise ConfigError(f"unknown JuPedSim model {name!r}")


class JuPedSimPolicy:
    """One of JuPedSim's models in the scaled frame of the module docstring.

    Args:
        model: ``social-force``, ``collision-free-speed`` or ``anticipation-velocity``.
        config: the run (polygon, eps, seed).
        params: every ``jps.*`` key resolved.
    """

    checked = ("v_next", "r_next")

    @classmethod
    def from_config(cls, name: str, config: RunConfig, params: dict) -> JuPedSimPolicy:
        return cls(name, config, params)

    def __init__(self, model: str, config: RunConfig, params: dict) -> None:
        self.name, self.eps = model, config.model.eps
        self.scale = float(params["jps.scale"])
        self.radius_m = float(params["jps.radius"]) / self.scale
        self.car_length = config.world.car_length  # jps.radius is for the run's car
        self.speed = float(params["jps.speed"])
        if self.radius_m > MAX_RADIUS:
            raise ConfigError(
                f"jps.radius {params['jps.radius']:g} is {self.radius_m:g} m in "
                f"JuPedSim's frame (at most {MAX_RADIUS:g}): raise jps.scale"
            )
        self.dt = self.speed / (self.scale * PEDESTRIAN_SPEED) * self.eps  # seconds per step
        v = np.asarray(config.world.vertices, float) / self.scale
        lo, hi = v.min(0), v.max(0)
        lo, hi = lo - (hi - lo), hi + (hi - lo)
        self.box = (lo, hi)
        area = [(lo[0], lo[1]), (hi[0], lo[1]), (hi[0], hi[1]), (lo[0], hi[1])]
        # with walls: a shapely polygon with holes (None: the box, as JuPedSim's own list)
        self.walkable = (
            walkable(Area.of(config.world), area, self.scale) if config.world.walled else None
        )
        geometry = area if self.walkable is None else self.walkable
        self.sim = jps.Simulation(model=_model(model, config.seed), geometry=geometry, dt=self.dt)
        self.stage = self.sim.add_direct_steering_stage()
        self.journey = self.sim.add_journey(jps.JourneyDescription([self.stage]))
        self.agents: dict[str, int] = {}  # body id -> JuPedSim agent id
        self.ghosts: list[int] = []
        self.shrunk: set[str] = set()  # bodies admitted with less than their radius

    def _inside(self, p: np.ndarray) -> np.ndarray:
        if self.walkable is not None:
            return shapely.contains_xy(self.walkable, p[:, 0], p[:, 1])
        lo, hi = self.box
        return np.all((p > lo) & (p < hi), axis=1)

    def _ahead(self, p: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """A ghost's target, so that it walks on from ``p`` [2] (m) along ``direction``
        [2] (unit, or zero at rest): far along the ray but inside the walkable area, which
        JuPedSim's every target must be (a SUMO car crossing the area drove its ghost's
        target off it): the box's edge on the ray, halved until inside; else ``p``."""
        lo, hi = self.box
        with np.errstate(divide="ignore", invalid="ignore"):
            exit_t = np.where(direction > 0, (hi - p) / direction, (lo - p) / direction)
        reach = 0.99 * min(float(np.min(exit_t, initial=np.inf, where=direction != 0)), 1e3)
        for _ in range(8):
            q = p + direction * reach
            if self._inside(q[None])[0]:
                return q
            reach /= 2
        return p

    def _fit(self, p: np.ndarray, radius_m: np.ndarray) -> np.ndarray:
        """Radii ``[k]`` (m) that keep the discs at ``p [k, 2]`` (m) off every wall."""
        if self.walkable is None:
            return radius_m
        wall = shapely.distance(self.walkable.boundary, shapely.points(p))
        return np.minimum(radius_m, WALL_FIT * wall)

    def _parameters(self, position, velocity, speed_m_s, radius_m):
        common = dict(
            position=tuple(position),
            journey_id=self.journey,
            stage_id=self.stage,
            radius=radius_m,
            desired_speed=speed_m_s,
        )
        if self.name == "social-force":
            n = float(np.hypot(*velocity))
            heading = tuple(velocity / n) if n > 0 else (1.0, 0.0)
            return jps.SocialForceModelAgentParameters(
                velocity=tuple(velocity), orientation=heading, **common
            )
        if self.name == "collision-free-speed":
            return jps.CollisionFreeSpeedModelAgentParameters(**common)
        return jps.AnticipationVelocityModelAgentParameters(**common)

    def _admit(self, inp: PolicyInput, ids: list[str], r_m: np.ndarray, per_s: float) -> None:
        """Adds the bodies new to JuPedSim; with walls, gives a body that was admitted
        closer to a wall than its radius as much of its radius as its place now allows."""
        # (a body of another size than the run's car: jps.radius scaled by its length)
        own = np.minimum(per_body(self.radius_m, inp.length, self.car_length, len(ids)), MAX_RADIUS)
        fit = self._fit(r_m, own)
        speed_m_s = self.speed * per_s
        for k, i in enumerate(ids):
            if i not in self.agents:
                try:
                    self.agents[i] = self.sim.add_agent(
                        self._parameters(r_m[k], inp.v[k] * per_s, speed_m_s, float(fit[k]))
                    )
                except RuntimeError as e:  # JuPedSim refuses overlapping agents
                    raise PolicyFailed(inp.step, self.name, f"body {i}: {e}") from None
                if fit[k] < own[k]:
                    self.shrunk.add(i)
        for i in list(self.shrunk):
            if i not in self.agents:
                self.shrunk.discard(i)
                continue
            k = ids.index(i)
            self.sim.agent(self.agents[i]).model.radius = float(fit[k])
            if fit[k] >= own[k]:
                self.shrunk.discard(i)

    def step(self, inp: PolicyInput) -> PolicyOutput:
        to_m = 1.0 / self.scale
        per_s = to_m / (self.dt / self.eps)  # model velocity -> m/s
        for jid in self.ghosts:
            self.sim.mark_agent_for_removal(jid)
        self.ghosts = []
        ids = [str(i) for i in inp.ids.tolist()]
        for gone in set(self.agents) - set(ids):
            self.sim.mark_agent_for_removal(self.agents.pop(gone))
        r_m = inp.r * to_m
        if not np.all(self._inside(r_m)):
            k = int(np.flatnonzero(~self._inside(r_m))[0])
            # JuPedSim's forces can push a body off (social-force, Bologna B), and in SUMO,
            # SUMO drives a learner it captured onto a lane
            raise PolicyFailed(
                inp.step,
                self.name,
                f"body {ids[k]} left JuPedSim's walkable area "
                + (
                    "(the driving polygon's box grown by its size on every side)"
                    if self.walkable is None
                    else "(the driving area less its obstacles)"
                ),
            )
        self._admit(inp, ids, r_m, per_s)
        o_m = inp.others_r * to_m
        inside = np.flatnonzero(self._inside(o_m))
        radii = np.minimum(0.5 * np.hypot(inp.others_length, inp.others_width) * to_m, MAX_RADIUS)
        radii[inside] = self._fit(o_m[inside], radii[inside])
        for k in inside:
            v = inp.others_v[k] * per_s
            s = max(float(np.hypot(*v)), 1e-6)
            try:
                jid = self.sim.add_agent(self._parameters(o_m[k], v, s, float(radii[k])))
            except RuntimeError:
                continue  # overlapping a body already there: JuPedSim cannot hold it
            self.sim.agent(jid).target = tuple(self._ahead(o_m[k], v / s))
            self.ghosts.append(jid)
        dest_m = inp.dest * to_m
        for k, i in enumerate(ids):
            self.sim.agent(self.agents[i]).target = tuple(dest_m[k])
        try:
            self.sim.iterate()
        except RuntimeError as e:  # e.g. a destination outside the walkable area
            raise PolicyFailed(inp.step, self.name, str(e)) from None
        r_next = (
            np.array(
                [self.sim.agent(self.agents[i]).position for i in ids], dtype=np.float64
            ).reshape(-1, 2)
            * self.scale
        )
        return baseline_output(inp, (r_next - inp.r) / self.eps, self.eps)


def walkable(area: Area, box: list, scale: float):
    """JuPedSim's walkable area with walls, in its frame (``scale`` model units per m): the
    driving polygon when walled, else ``box``, less every obstacle (a shapely polygon with
    holes; an obstacle on the boundary cuts the boundary instead)."""
    outer = shapely.Polygon(area.outer.vertices / scale if area.walled else np.asarray(box))
    holes = [shapely.Polygon(h.vertices / scale) for h in area.holes]
    if not outer.is_valid or not all(h.is_valid for h in holes):
        raise ConfigError("the driving polygon or an obstacle crosses itself")
    return outer.difference(shapely.union_all(holes)) if holes else outer
