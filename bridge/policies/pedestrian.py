"""JuPedSim's pedestrian models as policies: ``social-force``, ``collision-free-speed``,
``anticipation-velocity`` (``jupedsim`` 1.4, the simulator SUMO uses for pedestrians).

The only module that imports ``jupedsim``. JuPedSim works in metres and seconds and
refuses agent radii above 2 m, so it runs in a scaled frame:

- lengths: ``jps.scale`` model units per JuPedSim metre (default 500: the agent radius
  ``jps.radius``, half the car length 130, becomes a 0.26 m pedestrian; the car's
  covering disc, 147.6, would overlap neighbours of the paper's spawn, which keeps only one
  car length between centres, and JuPedSim refuses overlapping agents);
- time: one model step is ``speed / (scale * 1.2 m/s)`` seconds (9.39e-4 s at the
  defaults), so that the cruising speed ``jps.speed`` is JuPedSim's default pedestrian
  speed 1.2 m/s; the model parameters (time gaps, reaction times, force ranges) keep
  JuPedSim's defaults in that frame. One ``iterate`` per step, ``dt`` = that time.

Walkable area: the driving polygon's bounding box grown by its own size on every side (the
model's polygon does not confine cars; JuPedSim needs every agent inside its geometry).
Each body's target is its destination, set every step (a direct-steering stage). The
policy's bodies live in one JuPedSim simulation for the whole run (the models keep their
own state: velocities, orientations), so the loop's Euler rule holds by construction:
v(t + eps) = (JuPedSim's new position - r) / eps. Every other body is re-added each step
as a ghost agent at its position, walking on at its velocity, and removed the step after
(a ghost that would overlap an agent is left out: JuPedSim refuses it). A body JuPedSim
refuses ends the run as a failed policy step (status ``diverged``, outputs kept).
JuPedSim's state cannot be saved, so these policies refuse ``--resume``.
"""

from __future__ import annotations

import jupedsim as jps
import numpy as np

from bridge.core.config import RunConfig
from bridge.core.errors import ConfigError, PolicyFailed
from bridge.policies.base import PolicyInput, PolicyOutput, baseline_output

PEDESTRIAN_SPEED = 1.2  # m/s, JuPedSim's default desired speed
MAX_RADIUS = 2.0  # m, JuPedSim refuses larger agents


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
        self.sim = jps.Simulation(model=_model(model, config.seed), geometry=area, dt=self.dt)
        self.stage = self.sim.add_direct_steering_stage()
        self.journey = self.sim.add_journey(jps.JourneyDescription([self.stage]))
        self.agents: dict[str, int] = {}  # body id -> JuPedSim agent id
        self.ghosts: list[int] = []

    def _inside(self, p: np.ndarray) -> np.ndarray:
        lo, hi = self.box
        return np.all((p > lo) & (p < hi), axis=1)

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
            raise ConfigError(
                f"{self.name}: body {ids[k]} left JuPedSim's walkable area "
                "(the driving polygon's box grown by its size on every side)"
            )
        speed_m_s = self.speed * per_s
        for k, i in enumerate(ids):
            if i not in self.agents:
                try:
                    self.agents[i] = self.sim.add_agent(
                        self._parameters(r_m[k], inp.v[k] * per_s, speed_m_s, self.radius_m)
                    )
                except RuntimeError as e:  # JuPedSim refuses overlapping agents
                    raise PolicyFailed(inp.step, self.name, f"body {i}: {e}") from None
        o_m = inp.others_r * to_m
        inside = self._inside(o_m)
        radii = 0.5 * np.hypot(inp.others_length, inp.others_width) * to_m
        for k in np.flatnonzero(inside):
            v = inp.others_v[k] * per_s
            s = max(float(np.hypot(*v)), 1e-6)
            try:
                jid = self.sim.add_agent(self._parameters(o_m[k], v, s, min(radii[k], MAX_RADIUS)))
            except RuntimeError:
                continue  # overlapping a body already there: JuPedSim cannot hold it
            # a ghost walks on at its velocity (a target far ahead; at rest: where it is)
            ahead = o_m[k] + v / s * 1e3
            self.sim.agent(jid).target = tuple(ahead)
            self.ghosts.append(jid)
        dest_m = inp.dest * to_m
        for k, i in enumerate(ids):
            self.sim.agent(self.agents[i]).target = tuple(dest_m[k])
        self.sim.iterate()
        r_next = (
            np.array(
                [self.sim.agent(self.agents[i]).position for i in ids], dtype=np.float64
            ).reshape(-1, 2)
            * self.scale
        )
        return baseline_output(inp, (r_next - inp.r) / self.eps, self.eps)
