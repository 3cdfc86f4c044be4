"""What decides a body's next velocity: the :class:`Policy` protocol and its registry.

The coupling loop groups the bodies it drives by policy and asks each policy for its
bodies' motion over one step from the same snapshot at t. Every policy senses every other
body (other policies' bodies, SUMO-driven vehicles, persons) as ``others``.

- ``learned`` (the default): the paper's model, :func:`bridge.learner.step_arrays`, with its
  own trapezoid kinematics (MODEL.md), bit for bit as before policies existed.
- the baselines (``straight``, ``orca``, the JuPedSim models) give only a new velocity
  v(t + eps); one integration rule serves them all, explicit Euler on the new velocity
  r(t + eps) = r(t) + eps v(t + eps) (:func:`bridge.kinematics.euler_np`), the rule RVO2
  and JuPedSim apply themselves, under which ORCA's collision-free guarantee holds. Their
  heading is the direction of their velocity (the last one while at rest), so the
  collision test orients their rectangles along the velocity.

A baseline drives at the learned car's free cruising speed :data:`CRUISE` towards its
destination when nothing is in the way: the speed that minimises the paper's own phi0
alone, s = (1 - s^2)^(3/2), s = 0.5636 v_max (measured on the ``alone`` preset: median
speed 0.56362 over steps 200-3000, seeds 0-2, both the faithful and the stabilised model).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from bridge.config import ConfigError, PolicyConfig, RunConfig

#: the learned car's free cruising speed in units of v_max: s = (1 - s^2)^(3/2)
CRUISE = 0.5636241621613103
#: the learned car's top speed in units of v_max: sigmoid(sqrt 2) (MODEL.md)
TOP_SPEED = 1.0 / (1.0 + math.exp(-math.sqrt(2.0)))


@dataclass(frozen=True)
class PolicyInput:
    """One policy's bodies at the start of a step, and everything else it senses.

    Attributes:
        step: index of the step.
        ids: ``[n]`` the policy's bodies.
        r, v, heading, dest: ``[n, 2]`` model units (dest: the destination R in use).
        W, b, h: the bodies' network parameters ``[n, 26, 28]``, ``[n, 26]``, hidden
            state ``[n, 24]`` (used by the learned model only).
        others_ids: ``[m]`` every other body; others_r, others_v, others_heading: ``[m, 2]``.
        others_length, others_width: ``[m]``.
        buffers: optional ``(W, b, h)`` arrays shaped like W, b, h that the policy may
            write its new parameters into and return as its output's W, b, h, instead of
            allocating (the learned model does). The coupling lends them for this call only:
            nobody else holds them (see ``Coupling._buffers``).

    A policy keeps no reference to the input's arrays after :meth:`Policy.step` returns.
    """

    step: int
    ids: np.ndarray
    r: np.ndarray
    v: np.ndarray
    heading: np.ndarray
    dest: np.ndarray
    W: np.ndarray
    b: np.ndarray
    h: np.ndarray
    others_ids: np.ndarray
    others_r: np.ndarray
    others_v: np.ndarray
    others_heading: np.ndarray
    others_length: np.ndarray
    others_width: np.ndarray
    buffers: tuple | None = None


@dataclass(frozen=True)
class PolicyOutput:
    """What a policy decided for its bodies (numpy, model units).

    Attributes:
        r_next, v_next, heading_next: ``[n, 2]`` at t + eps.
        inputs: ``[n, 4]`` phi1..phi4 (NaN where the policy has none).
        loss: ``[n, 4]`` H, phi0, phi1, phi2 (NaN where the policy has none).
        W, b, h: the parameters to carry (the input's where the policy does not learn,
            or the input's ``buffers`` written in place). They pass to the coupling: the
            policy keeps no reference to them.
        grad_norm: ``[n]`` the learned model's gradient norms, NaN where the new W or b
            is not finite (the compiled kernel's certificate), or None.
    """

    r_next: np.ndarray
    v_next: np.ndarray
    heading_next: np.ndarray
    inputs: np.ndarray
    loss: np.ndarray
    W: np.ndarray
    b: np.ndarray
    h: np.ndarray
    grad_norm: np.ndarray | None = None


class Policy(Protocol):
    """Decides the next velocity (and with it the motion) of a group of bodies.

    Attributes:
        name: the registry name.
        checked: the output fields that must stay finite (the loop stops with
            :class:`~bridge.coupling.ModelDiverged` otherwise).
        quick_checked: optional, six output fields whose finiteness implies checked's
            (read in one compiled pass; see :class:`LearnedPolicy`).
    """

    name: str
    checked: tuple[str, ...]

    def step(self, inp: PolicyInput) -> PolicyOutput:
        """The motion of ``inp``'s bodies over one step, from the snapshot at t."""


@dataclass(frozen=True)
class Param:
    """One policy parameter (``<family>.<key>`` in ``--set`` and SUMO ``bridge.*`` params).

    Attributes:
        key: full key, e.g. ``orca.time_horizon``.
        default: a number, or a callable ``RunConfig -> number`` (derived from the car).
        help: one line with units; says how a derived default is derived.
        integer: the value must be a positive integer.
        minimum: exclusive lower bound.
    """

    key: str
    default: float | Callable[[RunConfig], float]
    help: str
    integer: bool = False
    minimum: float = 0.0

    def parse(self, value: Any, origin: str) -> float | int:
        """Validate a value (number or text); ConfigError naming the key and ``origin``."""
        try:
            x = float(value) if not isinstance(value, bool) else math.nan
        except (TypeError, ValueError):
            x = math.nan
        bad = not math.isfinite(x) or x <= self.minimum or (self.integer and x != int(x))
        if bad:
            kind = "an integer" if self.integer else "a number"
            raise ConfigError(f"{origin}: policy parameter {self.key} must be {kind} > "
                              f"{self.minimum:g}, got {value!r}")  # fmt: skip
        return int(x) if self.integer else x

    def default_for(self, config: RunConfig) -> float:
        return self.default(config) if callable(self.default) else self.default


@dataclass(frozen=True)
class PolicySpec:
    """A registered policy.

    Attributes:
        name: what ``--policy`` and ``bridge.policy`` take.
        description: one line for ``--help``.
        build: ``(config, params) -> Policy`` (params: every key resolved to a value).
        params: its parameters.
        package: the library it needs (None: none), named when it fails to import.
        resumable: its state is saved by a checkpoint (stateless policies are).
    """

    name: str
    description: str
    build: Callable[[RunConfig, dict], Policy]
    params: tuple[Param, ...] = ()
    package: str | None = None
    resumable: bool = True

    def resolve(self, config: RunConfig, given: dict, origin: str) -> dict:
        """Every parameter's value: given ones validated, the rest defaulted."""
        known = {p.key: p for p in self.params}
        values = {k: p.default_for(config) for k, p in known.items()}
        for k, v in given.items():
            values[k] = known[k].parse(v, origin)
        return values


def _learned(config: RunConfig, params: dict) -> Policy:
    return LearnedPolicy(config)


def _straight(config: RunConfig, params: dict) -> Policy:
    return StraightPolicy(config.model.eps, params["straight.speed"])


def _orca(config: RunConfig, params: dict) -> Policy:
    from bridge.orca import OrcaPolicy  # the only importer of pyrvo

    return OrcaPolicy(config.model.eps, params, config.seed)


def _jupedsim(model: str) -> Callable[[RunConfig, dict], Policy]:
    def build(config: RunConfig, params: dict) -> Policy:
        from bridge.pedestrian_models import JuPedSimPolicy  # the only importer of jupedsim

        return JuPedSimPolicy(model, config, params)

    return build


def half_diagonal(config: RunConfig) -> float:
    """Radius of the disc that covers the car: half its diagonal (147.6 for 260 x 140)."""
    return 0.5 * math.hypot(config.world.car_length, config.world.car_width)


def cruise_speed(config: RunConfig) -> float:
    return CRUISE * config.model.v_max


def top_speed(config: RunConfig) -> float:
    return TOP_SPEED * config.model.v_max


def _speed_param(family: str) -> Param:
    return Param(f"{family}.speed", cruise_speed,
                 "preferred speed (default: the learned car's free cruising speed "
                 "0.5636 v_max)")  # fmt: skip


ORCA_PARAMS = (
    Param("orca.radius", half_diagonal, "disc radius (default: half the car's diagonal, "
          "147.6 for 260 x 140)"),
    Param("orca.max_speed", top_speed, "max speed (default: the learned car's top speed "
          "0.804 v_max)"),
    _speed_param("orca"),
    Param("orca.time_horizon", 100.0, "time horizon against other bodies (steps)"),
    Param("orca.neighbour_distance", 2000.0, "neighbour distance (model units)"),
    Param("orca.max_neighbours", 10, "max neighbours", integer=True),
    Param("orca.perturb", 0.0, "random perturbation of the preferred velocity, a fraction of "
          "its speed, drawn per step from (seed, step) (0: off; RVO2's Circle example "
          "uses 1e-4 against symmetric deadlock)", minimum=-1e-300),
)  # fmt: skip
JPS_PARAMS = (
    Param("jps.scale", 500.0, "model units per JuPedSim metre (the 130 radius: 0.26 m)"),
    Param("jps.radius", lambda c: 0.5 * c.world.car_length, "agent radius, model units "
          "(default: half the car length, 130: JuPedSim refuses overlapping agents, and "
          "spawns keep one car length between centres)"),
    _speed_param("jps"),
)  # fmt: skip

POLICIES: dict[str, PolicySpec] = {
    s.name: s
    for s in (
        PolicySpec("learned", "the paper's model (MODEL.md), one network per car", _learned),
        PolicySpec(
            "straight",
            "heads at its destination at cruising speed, no avoidance",
            _straight,
            (_speed_param("straight"),),
        ),  # fmt: skip
        PolicySpec("orca", "ORCA (RVO2 through pyrvo)", _orca, ORCA_PARAMS, "pyrvo"),
        PolicySpec(
            "social-force",
            "JuPedSim's social force model",
            _jupedsim("social-force"),
            JPS_PARAMS,
            "jupedsim",
            resumable=False,
        ),  # fmt: skip
        PolicySpec(
            "collision-free-speed",
            "JuPedSim's collision-free speed model",
            _jupedsim("collision-free-speed"),
            JPS_PARAMS,
            "jupedsim",
            resumable=False,
        ),  # fmt: skip
        PolicySpec(
            "anticipation-velocity",
            "JuPedSim's anticipation velocity model",
            _jupedsim("anticipation-velocity"),
            JPS_PARAMS,
            "jupedsim",
            resumable=False,
        ),  # fmt: skip
    )
}
PARAMS: dict[str, Param] = {p.key: p for s in POLICIES.values() for p in s.params}


def get_spec(name: str, origin: str = "policy") -> PolicySpec:
    """The registered policy ``name``; ConfigError listing the valid names otherwise."""
    try:
        return POLICIES[name]
    except KeyError:
        raise ConfigError(f"{origin}: unknown policy {name!r} (valid: "
                          f"{', '.join(POLICIES)})") from None  # fmt: skip


def check_params(params, origin: str) -> None:
    """Every key known and every value valid (ConfigError naming key and origin)."""
    for key, value in params:
        if key not in PARAMS:
            raise ConfigError(f"{origin}: unknown policy parameter {key!r} (known: "
                              f"{', '.join(PARAMS)})")  # fmt: skip
        PARAMS[key].parse(value, origin)


def build(config: RunConfig, name: str | None = None) -> Policy:
    """The policy ``name`` (default: ``config.policy.name``) with ``config.policy.params``.

    Raises:
        ConfigError: unknown name or parameter, or the policy's library failed to import
            (one line naming the package).
    """
    pc: PolicyConfig = config.policy
    spec = get_spec(name or pc.name)
    own = {k: v for k, v in pc.params if k in {p.key for p in spec.params}}
    values = spec.resolve(config, own, "policy parameters")
    try:
        return spec.build(config, values)
    except ImportError as e:
        raise ConfigError(f"policy {spec.name} needs the package {spec.package} "
                          f"(pip install {spec.package}): {e}") from None  # fmt: skip


def help_text() -> str:
    """Every policy and parameter with its default, for ``--help``."""
    cfg = RunConfig()
    lines = [f"{s.name}: {s.description}" for s in POLICIES.values()]
    for p in PARAMS.values():
        d = p.default_for(cfg)
        lines.append(f"{p.key} = {d:.4g}: {p.help}")
    return "; ".join(lines)


# -- the policies without a library --------------------------------------------------


def nan_rows(n: int) -> np.ndarray:
    return np.full((n, 4), np.nan)


def towards(r: np.ndarray, dest: np.ndarray, speed: float, eps: float) -> np.ndarray:
    """``[n, 2]`` velocity of magnitude ``speed`` from r to dest, slower where a step of
    ``eps`` would overshoot it (zero on the destination)."""
    d = dest - r
    dist = np.hypot(d[:, 0], d[:, 1])
    scale = np.minimum(speed, dist / eps) / np.where(dist > 0, dist, 1.0)
    return d * scale[:, None]


def baseline_output(inp: PolicyInput, v_next: np.ndarray, eps: float) -> PolicyOutput:
    """The baselines' one integration rule (explicit Euler on the new velocity) and
    heading along the velocity."""
    from bridge.kinematics import euler_np, heading_np

    v_next = np.asarray(v_next, dtype=np.float64)
    n = len(inp.ids)
    return PolicyOutput(euler_np(inp.r, v_next, eps), v_next, heading_np(v_next, inp.heading),
                        nan_rows(n), nan_rows(n), inp.W, inp.b, inp.h)  # fmt: skip


@dataclass(frozen=True)
class StraightPolicy:
    """Heads at its destination at ``speed``, no avoidance (the floor every avoider must
    beat)."""

    eps: float
    speed: float
    name: str = "straight"
    checked: tuple[str, ...] = ("v_next", "r_next")

    def step(self, inp: PolicyInput) -> PolicyOutput:
        return baseline_output(inp, towards(inp.r, inp.dest, self.speed, self.eps), self.eps)


@dataclass
class LearnedPolicy:
    """The paper's model: invariants, loss, one gradient step, second pass, trapezoid."""

    config: RunConfig
    name: str = "learned"
    checked: tuple[str, ...] = ("loss", "W", "b", "h", "v_next", "r_next")
    neighbours: Any = field(default=None, repr=False)
    #: what proves ``checked`` finite in one cheap pass: the compiled kernel's grad_norm
    #: certifies W (which is most of the state: 40 ms a step to read at 10^5 cars)
    quick_checked: tuple[str, ...] | None = None
    #: the compiled kernel (learner.step_arrays' numba branch), called without the
    #: StepInput and StepOutput between (~5 us of a ~150 us loop step at N = 50)
    compiled: bool = field(default=False, init=False, repr=False)

    def __post_init__(self) -> None:
        from bridge.neighbours import NeighbourList

        m = self.config.model
        self.compiled = m.resolved_kernel == "numba"
        if self.compiled:
            self.quick_checked = ("loss", "grad_norm", "b", "h", "v_next", "r_next")
        if m.cutoff is not None:
            self.neighbours = NeighbourList(m.cutoff, m.skin, m.eps, m.v_max)

    def step(self, inp: PolicyInput) -> PolicyOutput:
        from bridge import kernels, learner

        m = self.config.model
        sensed_r, sensed_v = inp.others_r.reshape(-1, 2), inp.others_v.reshape(-1, 2)
        key = None
        if self.neighbours is not None:
            key = np.concatenate((inp.ids, inp.others_ids))
        if self.compiled:
            out = kernels.step_outputs(inp.W, inp.b, inp.h, inp.r, inp.v, inp.heading,
                                       inp.dest, sensed_r, sensed_v, m, self.neighbours, key,
                                       inp.buffers)  # fmt: skip
        else:
            s = learner.StepInput(W=inp.W, b=inp.b, h=inp.h, r=inp.r, v=inp.v,
                                  heading=inp.heading, dest=inp.dest, sensed_r=sensed_r,
                                  sensed_v=sensed_v)  # fmt: skip
            out = learner.step_arrays(s, m, self.neighbours, key, inp.buffers)
        return PolicyOutput(out.r_next, out.v_next, out.heading_next, out.inputs, out.loss,
                            out.W, out.b, out.h, out.grad_norm)  # fmt: skip
