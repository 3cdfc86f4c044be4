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
"""

from __future__ import annotations

import numpy as np
import pyrvo

from bridge.core import libm
from bridge.core.config import RunConfig
from bridge.policies.base import PolicyInput, PolicyOutput, baseline_output, towards


class OrcaPolicy:
    """ORCA with the ``orca.*`` parameters (see the module docstring).

    Args:
        eps: time step.
        params: every ``orca.*`` key resolved (``bridge.policies.registry.PolicySpec.resolve``).
    """

    name = "orca"
    checked = ("v_next", "r_next")

    def __init__(self, eps: float, params: dict, seed: int = 0) -> None:
        self.eps, self.seed = eps, seed
        self.perturb = float(params["orca.perturb"])
        self.radius = float(params["orca.radius"])
        self.max_speed = float(params["orca.max_speed"])
        self.speed = float(params["orca.speed"])
        self.time_horizon = float(params["orca.time_horizon"])
        self.neighbour_distance = float(params["orca.neighbour_distance"])
        self.max_neighbours = int(params["orca.max_neighbours"])

    @classmethod
    def from_config(cls, name: str, config: RunConfig, params: dict) -> OrcaPolicy:
        return cls(config.model.eps, params, config.seed)

    def velocities(self, inp: PolicyInput) -> np.ndarray:
        """ORCA's new velocities of the policy's bodies: ``[n, 2]``."""
        sim = pyrvo.RVOSimulator()
        sim.set_time_step(self.eps)
        sim.set_agent_defaults(
            self.neighbour_distance,
            self.max_neighbours,
            self.time_horizon,
            self.time_horizon,
            self.radius,
            self.max_speed,
        )
        pref = towards(inp.r, inp.dest, self.speed, self.eps)
        if self.perturb > 0:
            # as RVO2's Circle example, against deadlock by symmetry; drawn from (seed,
            # step) so that a run stays deterministic and resumable
            rng = np.random.default_rng([self.seed, inp.step])
            angle = rng.uniform(0.0, 2.0 * np.pi, len(pref))
            size = rng.uniform(0.0, self.perturb * self.speed, len(pref))
            pref = pref + size[:, None] * libm.unit(angle)
        for p, v, u in zip(inp.r.tolist(), inp.v.tolist(), pref.tolist(), strict=True):
            k = sim.add_agent(tuple(p))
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
        sim.do_step()
        out = np.empty((len(inp.ids), 2))
        for k in range(len(inp.ids)):
            u = sim.get_agent_velocity(k)
            out[k] = u.x, u.y
        return out

    def step(self, inp: PolicyInput) -> PolicyOutput:
        return baseline_output(inp, self.velocities(inp), self.eps)
