"""The policies by name, with their parameters: what ``--policy``, ``--set`` and a
scenario's ``bridge.policy`` take.

Each entry names its class as a ``"module:Class"`` string (as Gymnasium's registry does),
imported only when a run builds it: the registry never imports a policy, and a policy's
library (pyrvo, jupedsim) loads only where it drives. Every class has
``from_config(name, config, params)`` (params: every key of the entry resolved).
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from bridge.core.config import PolicyConfig, RunConfig
from bridge.core.errors import ConfigError
from bridge.policies.base import CRUISE, TOP_SPEED, Policy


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
            raise ConfigError(
                f"{origin}: policy parameter {self.key} must be {kind} > "
                f"{self.minimum:g}, got {value!r}"
            )
        return int(x) if self.integer else x

    def default_for(self, config: RunConfig) -> float:
        return self.default(config) if callable(self.default) else self.default


@dataclass(frozen=True)
class PolicySpec:
    """A registered policy.

    Attributes:
        name: what ``--policy`` and ``bridge.policy`` take.
        description: one line for ``--help``.
        entry: ``"module:Class"`` of the policy's class (imported when built).
        params: its parameters.
        package: the library it needs (None: none), named when it fails to import.
        extra: bridge's optional dependency group that installs ``package`` (None: a
            dependency of bridge itself).
        resumable: its state is saved by a checkpoint (stateless policies are).
    """

    name: str
    description: str
    entry: str
    params: tuple[Param, ...] = ()
    package: str | None = None
    resumable: bool = True
    extra: str | None = None

    def resolve(self, config: RunConfig, given: dict, origin: str) -> dict:
        """Every parameter's value: given ones validated, the rest defaulted."""
        known = {p.key: p for p in self.params}
        values = {k: p.default_for(config) for k, p in known.items()}
        for k, v in given.items():
            values[k] = known[k].parse(v, origin)
        return values


#: ORCA's neighbour distance in car lengths (2000 for the paper's 260-unit car)
NEIGHBOUR_LENGTHS = 2000.0 / 260.0
#: the car's length in JuPedSim's frame (m): its half-length radius is a 0.26 m pedestrian
PEDESTRIAN_LENGTH_M = 0.52


def half_diagonal(config: RunConfig) -> float:
    """Radius of the disc that covers the car: half its diagonal (147.6 for 260 x 140)."""
    return 0.5 * math.hypot(config.world.car_length, config.world.car_width)


def cruise_speed(config: RunConfig) -> float:
    return CRUISE * config.model.v_max


def top_speed(config: RunConfig) -> float:
    return TOP_SPEED * config.model.v_max


def _speed_param(family: str) -> Param:
    return Param(
        f"{family}.speed",
        cruise_speed,
        "preferred speed (default: the learned car's free cruising speed 0.5636 v_max)",
    )


ORCA_PARAMS = (
    Param(
        "orca.radius",
        half_diagonal,
        "disc radius of the run's car, a body of another size's scaled by its diagonal "
        "(default: half the car's diagonal, 147.6 for 260 x 140)",
    ),
    Param(
        "orca.max_speed", top_speed, "max speed (default: the learned car's top speed 0.804 v_max)"
    ),
    _speed_param("orca"),
    Param("orca.time_horizon", 100.0, "time horizon against other bodies (steps)"),
    Param(
        "orca.time_horizon_obst",
        100.0,
        "time horizon against walls and obstacles (steps; default: the agent time "
        "horizon's, as RVO2's Blocks, Circle and Roadmap examples set them equal)",
    ),
    Param(
        "orca.neighbour_distance",
        lambda c: NEIGHBOUR_LENGTHS * c.world.car_length,
        "neighbour distance (model units; default 2000 for the 260-unit car, 7.7 car lengths)",
    ),
    Param("orca.max_neighbours", 10, "max neighbours", integer=True),
    Param(
        "orca.perturb",
        0.0,
        "random perturbation of the preferred velocity, a fraction of "
        "its speed, drawn per step from (seed, step) (0: off; RVO2's Circle example "
        "uses 1e-4 against symmetric deadlock)",
        minimum=-1e-300,
    ),
)
JPS_PARAMS = (
    Param(
        "jps.scale",
        lambda c: c.world.car_length / PEDESTRIAN_LENGTH_M,
        "model units per JuPedSim metre (default: the car's length is 0.52 m, so its "
        "half-length radius a 0.26 m pedestrian's; 500 for the 260-unit car)",
    ),
    Param(
        "jps.radius",
        lambda c: 0.5 * c.world.car_length,
        "agent radius of the run's car, model units, a body of another length's scaled "
        "by it (default: half the car length, 130: JuPedSim refuses overlapping agents, "
        "and spawns keep one car length between centres)",
    ),
    _speed_param("jps"),
)

POLICIES: dict[str, PolicySpec] = {
    s.name: s
    for s in (
        PolicySpec(
            "learned",
            "the paper's model (bridge/model/MODEL.md), one network per car",
            "bridge.policies.learned:LearnedPolicy",
        ),
        PolicySpec(
            "straight",
            "heads at its destination at cruising speed, no avoidance",
            "bridge.policies.straight:StraightPolicy",
            (_speed_param("straight"),),
        ),
        PolicySpec(
            "orca",
            "ORCA (RVO2 through pyrvo)",
            "bridge.policies.orca:OrcaPolicy",
            ORCA_PARAMS,
            "pyrvo",
        ),
    )
    + tuple(
        PolicySpec(
            name,
            f"JuPedSim's {model} model",
            "bridge.policies.pedestrian:JuPedSimPolicy",
            JPS_PARAMS,
            "jupedsim",
            resumable=False,
            extra="pedestrians",
        )
        for name, model in (
            ("social-force", "social force"),
            ("collision-free-speed", "collision-free speed"),
            ("anticipation-velocity", "anticipation velocity"),
        )
    )
}
PARAMS: dict[str, Param] = {p.key: p for s in POLICIES.values() for p in s.params}


def get_spec(name: str, origin: str = "policy") -> PolicySpec:
    """The registered policy ``name``; ConfigError listing the valid names otherwise."""
    try:
        return POLICIES[name]
    except KeyError:
        raise ConfigError(
            f"{origin}: unknown policy {name!r} (valid: {', '.join(POLICIES)})"
        ) from None


def check_params(params, origin: str) -> None:
    """Every key known and every value valid (ConfigError naming key and origin)."""
    for key, value in params:
        if key not in PARAMS:
            raise ConfigError(
                f"{origin}: unknown policy parameter {key!r} (known: {', '.join(PARAMS)})"
            )
        PARAMS[key].parse(value, origin)


def policy_config(name: str, params=(), origin: str = "policy parameters") -> PolicyConfig:
    """A :class:`~bridge.core.config.PolicyConfig` whose name is registered and whose
    parameters are known and valid, typed (ConfigError naming the key and ``origin``).

    Args:
        name: the policy. params: ``(key, value)`` pairs, values as numbers or text.
    """
    get_spec(name)
    params = list(params)
    check_params(params, origin)
    return PolicyConfig(name, tuple(sorted((k, PARAMS[k].parse(v, origin)) for k, v in params)))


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
    module, _, name = spec.entry.partition(":")
    try:
        cls = getattr(importlib.import_module(module), name)
    except ImportError as e:
        how = f"pip install {spec.package}"
        if spec.extra:  # (a checkout installs its extras with -e '.[extra]')
            how = f"bridge's extra [{spec.extra}]: pip install -e '.[{spec.extra}]'"
        raise ConfigError(
            f"policy {spec.name} needs the package {spec.package} ({how}): {e}"
        ) from None
    return cls.from_config(spec.name, config, values)


def help_text() -> str:
    """Every policy and parameter with its default, for ``--help``."""
    cfg = RunConfig()
    lines = [f"{s.name}: {s.description}" for s in POLICIES.values()]
    for p in PARAMS.values():
        d = p.default_for(cfg)
        lines.append(f"{p.key} = {d:.4g}: {p.help}")
    return "; ".join(lines)
