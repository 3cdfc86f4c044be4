"""Configuration: frozen dataclasses, parsed once at the CLI boundary and passed down.

Every number here is in model units (MODEL.md): time step ``eps``, lengths such that the
paper's car is 260 x 140 and the maximum speed is ``v_max`` per unit time.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re
from dataclasses import dataclass, field
from importlib.metadata import version

from bridge.core.errors import ConfigError
from bridge.core.units import PAPER_CAR_LENGTH, PAPER_CAR_WIDTH, lambda_from_paper

#: the installed package's version (pyproject.toml is its one definition)
VERSION = version("bridge")
#: the kinds of bodies a learner feels (MODEL.md section 15), in the order of their codes
#: 0..3: cars (the learning particles and every body the bridge drives), SUMO-driven
#: vehicles (and the standalone world's scripted bodies), persons, walls
KINDS = ("car", "vehicle", "person", "wall")
RECURRENCE_PATTERN = re.compile(r"^(elman|sync|settle-([1-9][0-9]*))$")


@dataclass(frozen=True)
class ModelConfig:
    """The learning model of one particle type (MODEL.md).

    Attributes:
        lambda1: weight of the 1/d^3 repulsion invariant phi1 (model units^3).
        lambda2: weight of the approach-rate invariant phi2 (model units^3).
        eta: learning rate of the per-particle gradient step.
        eps: time step (model time units).
        v_max: maximum speed (model length per model time).
        recurrence: ``elman``, ``sync`` or ``settle-K``; of the 754 parameters a one-step
            gradient trains elman 754, sync 58, settle-1 10, settle-2 at most 178,
            settle-K>=3 754 (:func:`bridge.model.network.trainable_mask`).
        order: estimate order of the other particles in the loss, 1 (default) or 0.
        inputs: ``raw`` (the paper) or ``log1p`` (stabiliser: signed log1p of phi1, phi2).
        grad_clip: per-particle gradient 2-norm cap, or None (the paper: no cap).
        distance_floor: pair distances below this are clamped, so that coincident
            particles give finite terms (model length units).
        speed_floor: the activation's slowest speed as a share of v_max. 0.5 (the paper):
            speed = sigma(|z|) in [0.5, sigma(sqrt 2)]; below it the sigmoid is mapped
            affinely onto [speed_floor, sigma(sqrt 2)], so a car can slow to that (0: stop).
        extent: size-aware distance (model length units): the pair terms use the gap
            d = max(|dr| - extent, distance_floor) for 1/d^3 and -(dv.dr)/(|dr| d^3),
            still Galilean and permutation invariant. 0 (the paper): centre distances.
        grad_steps: gradient steps per time step (MODEL.md steps 2-3 repeated with the
            same x and h_{t-1}); 1 is the paper.
        dtype: ``float64`` (default) or ``float32``.
        device: torch device string (the torch kernel runs there).
        kernel: ``auto`` (compiled numba kernel on the CPU, torch elsewhere), ``numba``
            or ``torch`` (the autograd reference).
        cutoff: neighbour cut-off radius (model length units), or None for exact
            all-pairs sums. See ``bridge.model.neighbours`` for its error bound.
        skin: extra radius of the neighbour list, so it is rebuilt only every few steps.
        vehicle_lambda1, vehicle_lambda2, vehicle_extent: the pair terms' lambda1, lambda2
            and extent for SUMO-driven vehicles and scripted bodies (kind ``vehicle``);
            None: the car's own (``lambda1``, ``lambda2``, ``extent``).
        person_lambda1, person_lambda2, person_extent: the same for pedestrians (kind
            ``person``: SUMO persons); None: the car's own.
        wall_lambda1, wall_lambda2, wall_extent: the same for walls (kind ``wall``: each
            wall segment felt through its closest point, at rest); None: the car's own.
            With every kind None the model is the paper's one kind (MODEL.md section 15).
    """

    lambda1: float = 1e6
    lambda2: float = 1e6
    eta: float = 0.5
    eps: float = 1.0
    v_max: float = 1.0
    recurrence: str = "elman"
    order: int = 1
    inputs: str = "raw"
    grad_clip: float | None = None
    distance_floor: float = 1e-3
    speed_floor: float = 0.5
    extent: float = 0.0
    grad_steps: int = 1
    dtype: str = "float64"
    device: str = "cpu"
    kernel: str = "auto"
    cutoff: float | None = None
    skin: float = 100.0
    vehicle_lambda1: float | None = None
    vehicle_lambda2: float | None = None
    vehicle_extent: float | None = None
    person_lambda1: float | None = None
    person_lambda2: float | None = None
    person_extent: float | None = None
    wall_lambda1: float | None = None
    wall_lambda2: float | None = None
    wall_extent: float | None = None

    def __post_init__(self) -> None:
        _check_number("lambda1", self.lambda1, minimum=0.0)
        for kind in KINDS[1:]:
            for term in ("lambda1", "lambda2", "extent"):
                value = getattr(self, f"{kind}_{term}")
                if value is not None:
                    _check_number(f"{kind}_{term}", value, minimum=0.0)
        _check_number("lambda2", self.lambda2, minimum=0.0)
        _check_number("eta", self.eta, exclusive_minimum=0.0)
        _check_number("eps", self.eps, exclusive_minimum=0.0)
        _check_number("v_max", self.v_max, exclusive_minimum=0.0)
        _check_number("distance_floor", self.distance_floor, exclusive_minimum=0.0)
        _check_number("speed_floor", self.speed_floor, minimum=0.0)
        if self.speed_floor > 0.5:
            raise ConfigError(f"speed_floor must be in [0, 0.5], got {self.speed_floor!r}")
        _check_number("extent", self.extent, minimum=0.0)
        if (
            not isinstance(self.grad_steps, int)
            or isinstance(self.grad_steps, bool)
            or self.grad_steps < 1
        ):
            raise ConfigError(f"grad_steps must be an integer >= 1, got {self.grad_steps!r}")
        if self.cutoff is not None and any(row[2] > 0.0 for row in self.kind_table):
            raise ConfigError(
                "extent cannot be combined with cutoff (the cut-off's error "
                "bound is derived for centre distances)"
            )
        if not RECURRENCE_PATTERN.match(self.recurrence):
            raise ConfigError(
                f"unknown recurrence {self.recurrence!r} (expected elman, sync or settle-K)"
            )
        if self.order not in (0, 1):
            raise ConfigError(f"order must be 0 or 1, got {self.order!r}")
        if self.inputs not in ("raw", "log1p"):
            raise ConfigError(f"inputs must be raw or log1p, got {self.inputs!r}")
        if self.grad_clip is not None:
            _check_number("grad_clip", self.grad_clip, exclusive_minimum=0.0)
        if self.dtype not in ("float64", "float32"):
            raise ConfigError(f"dtype must be float64 or float32, got {self.dtype!r}")
        if self.kernel not in ("auto", "numba", "torch"):
            raise ConfigError(f"kernel must be auto, numba or torch, got {self.kernel!r}")
        if self.kernel == "numba" and self.device != "cpu":
            raise ConfigError(f"the numba kernel runs on the CPU only, not {self.device!r}")
        if self.cutoff is not None:
            _check_number("cutoff", self.cutoff, exclusive_minimum=0.0)
        _check_number("skin", self.skin, exclusive_minimum=0.0)

    @property
    def resolved_kernel(self) -> str:
        """The kernel that runs: ``auto`` is numba on the CPU, torch on other devices."""
        if self.kernel == "auto":
            return "numba" if self.device == "cpu" else "torch"
        return self.kernel

    @functools.cached_property  # read every step: worked out once per config
    def kind_table(self) -> tuple[tuple[float, float, float], ...]:
        """``(lambda1, lambda2, extent)`` of each of :data:`KINDS`, in its order; a kind
        left None takes the car's own."""
        car = (float(self.lambda1), float(self.lambda2), float(self.extent))
        rows = [car]
        for kind in KINDS[1:]:
            given = (getattr(self, f"{kind}_{t}") for t in ("lambda1", "lambda2", "extent"))
            rows.append(
                tuple(c if g is None else float(g) for g, c in zip(given, car, strict=True))
            )
        return tuple(rows)

    @functools.cached_property
    def one_kind(self) -> bool:
        """Every body is felt as a car (the paper): the vehicle and person rows of
        :attr:`kind_table` are the car's. The wall row counts only where there are walls,
        so a wall kind given in a world without walls leaves the paper's step."""
        table = self.kind_table
        return table[1] == table[0] and table[2] == table[0]

    @property
    def settle_steps(self) -> int:
        """K of ``settle-K`` (0 for the carried-state modes)."""
        m = RECURRENCE_PATTERN.match(self.recurrence)
        return int(m.group(2)) if m and m.group(2) else 0


@dataclass(frozen=True)
class WorldConfig:
    """The standalone world of MODEL.md (and the geometry shared with SUMO scenarios).

    Attributes:
        n: number of learning particles.
        size: side of the square driving polygon (model length units); ignored when
            ``polygon`` is given.
        polygon: vertices of a simple driving polygon ``((x, y), ...)`` or None for the
            square ``[0, size]^2``.
        car_length: car length along the heading (model units).
        car_width: car width (model units).
        arrival_radius: a move that ends within this distance of R arrives.
        spawn_clearance: no two spawn positions closer than this (default: car length).
        obstacles: polygons ``(((x, y), ...), ...)`` inside the driving polygon that no
            spawn or destination may lie in (holes of the driving area); each edge is a
            wall.
        walls: the driving polygon's boundary is a wall too (the learners feel it, the
            baselines avoid it); off: it only says where spawns and destinations lie.
        route_hold: in a walled area, how much longer than the shortest the way round
            the corner a body steers for may grow before it turns to the shorter way
            (model units; 0: the shortest way's corner every step; None: the world's
            own, :attr:`bridge.sim.presets.Preset.route_hold` for a preset, else 0, the
            number a command's run records).
    """

    n: int = 50
    size: float = 5000.0
    polygon: tuple[tuple[float, float], ...] | None = None
    car_length: float = PAPER_CAR_LENGTH
    car_width: float = PAPER_CAR_WIDTH
    arrival_radius: float = 130.0
    spawn_clearance: float | None = None
    obstacles: tuple[tuple[tuple[float, float], ...], ...] = ()
    walls: bool = False
    route_hold: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.walls, bool):
            raise ConfigError(f"walls must be true or false, got {self.walls!r}")
        if isinstance(self.n, bool) or not isinstance(self.n, int) or self.n < 1:
            raise ConfigError(f"n must be a positive integer, got {self.n!r}")
        _check_number("size", self.size, exclusive_minimum=0.0)
        _check_number("car_length", self.car_length, exclusive_minimum=0.0)
        _check_number("car_width", self.car_width, exclusive_minimum=0.0)
        _check_number("arrival_radius", self.arrival_radius, exclusive_minimum=0.0)
        if self.spawn_clearance is not None:
            _check_number("spawn_clearance", self.spawn_clearance, minimum=0.0)
        if self.route_hold is not None:
            _check_number("route_hold", self.route_hold, minimum=0.0)

    @property
    def walled(self) -> bool:
        """Any wall at all: the boundary (``walls``) or an obstacle."""
        return self.walls or bool(self.obstacles)

    @property
    def clearance(self) -> float:
        return self.car_length if self.spawn_clearance is None else self.spawn_clearance

    @property
    def vertices(self) -> tuple[tuple[float, float], ...]:
        if self.polygon is not None:
            return self.polygon
        s = float(self.size)
        return ((0.0, 0.0), (s, 0.0), (s, s), (0.0, s))


@dataclass(frozen=True)
class OutputConfig:
    """What a run writes and when.

    Attributes:
        out: output folder (created; must not hold another run unless resuming).
        checkpoint_every: write ``checkpoint-<step>.npz`` every K steps (0: only at the end).
        keep_checkpoints: how many of the newest checkpoints to keep (0: all); older ones
            are removed once a newer one is written.
        trace_every: keep every K-th step in ``trace.parquet`` and ``fcd.parquet``.
        flush_every: steps buffered before a batch is flushed to disk.
        quiet: no progress bar and no summary table.
        fcd_radius: SUMO runs: ``fcd.parquet`` holds the learners and every body they
            sensed within this many metres of one (:mod:`bridge.sumo.frames`); None: every
            body they sensed.
        on_diverge: a particle whose network overflows: ``stop`` the run (the default,
            :class:`~bridge.core.errors.ModelDiverged`) or ``restore`` its initial network
            and go on, each restore reported (:mod:`bridge.sim.divergence`).
    """

    out: str | None = None
    checkpoint_every: int = 0
    keep_checkpoints: int = 3
    trace_every: int = 1
    flush_every: int = 200
    quiet: bool = False
    fcd_radius: float | None = 100.0
    on_diverge: str = "stop"

    def __post_init__(self) -> None:
        for name in ("checkpoint_every", "keep_checkpoints"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 0:
                raise ConfigError(f"{name} must be a non-negative integer, got {v!r}")
        for name in ("trace_every", "flush_every"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ConfigError(f"{name} must be a positive integer, got {v!r}")
        r = self.fcd_radius
        if r is not None and not (isinstance(r, int | float) and math.isfinite(r) and r >= 0):
            raise ConfigError(f"fcd_radius must be a number of metres >= 0 or None, got {r!r}")
        if self.on_diverge not in ("stop", "restore"):
            raise ConfigError(f"on_diverge must be stop or restore, got {self.on_diverge!r}")


@dataclass(frozen=True)
class PolicyConfig:
    """Which policy drives the bodies a run controls (:mod:`bridge.policies.registry`).

    Attributes:
        name: a registered policy (``learned``, the paper's model, by default); the
            registry checks names and parameters where a config is made from input
            (:func:`bridge.policies.registry.policy_config`) and again when it builds.
        params: ``((key, value), ...)`` sorted, e.g. ``(("orca.time_horizon", 50.0),)``;
            keys not given take their defaults (derived from the car where stated).
    """

    name: str = "learned"
    params: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ConfigError(f"policy must be a name, got {self.name!r}")

    def value(self, key: str, default=None):
        return dict(self.params).get(key, default)


@dataclass(frozen=True)
class RunConfig:
    """One run: model, world, length, seed, outputs and the policy."""

    model: ModelConfig = field(default_factory=ModelConfig)
    world: WorldConfig = field(default_factory=WorldConfig)
    output: OutputConfig = field(default_factory=OutputConfig)
    steps: int = 10000
    seed: int = 0
    policy: PolicyConfig = field(default_factory=PolicyConfig)

    def __post_init__(self) -> None:
        if not isinstance(self.steps, int) or self.steps < 0:
            raise ConfigError(f"steps must be a non-negative integer, got {self.steps!r}")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"seed must be a non-negative integer, got {self.seed!r}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @staticmethod
    def from_dict(d: dict) -> RunConfig:
        world = dict(d["world"])
        if world.get("polygon") is not None:
            world["polygon"] = tuple(tuple(float(c) for c in p) for p in world["polygon"])
        world["obstacles"] = tuple(
            tuple(tuple(float(c) for c in p) for p in ob) for ob in world.get("obstacles", ())
        )
        policy = d.get("policy") or {}  # a checkpoint without a policy section: learned
        return RunConfig(
            model=ModelConfig(**d["model"]),
            world=WorldConfig(**world),
            output=OutputConfig(**d["output"]),
            steps=int(d["steps"]),
            seed=int(d["seed"]),
            policy=PolicyConfig(
                policy.get("name", "learned"),
                tuple((str(k), v) for k, v in policy.get("params", ())),
            ),
        )


#: the model options that are lengths given for a car (MODEL.md section 15): every kind's
#: lambdas (scaled by k^3 for a car k times as long) and extents (by k)
CAR_LAMBDAS = tuple(
    f"{k}{t}" for k in ("", *(f"{k}_" for k in KINDS[1:])) for t in ("lambda1", "lambda2")
)
CAR_EXTENTS = tuple(f"{k}extent" for k in ("", *(f"{k}_" for k in KINDS[1:])))


def scaled_to_car(model: ModelConfig, length: float, only=None) -> ModelConfig:
    """``model`` with its lambdas and extents (:data:`CAR_LAMBDAS`, :data:`CAR_EXTENTS`),
    given for the paper's 260-unit car, for a car ``length`` units long: lambdas x (length
    / 260)^3 (``bridge.core.units.lambda_from_paper``), extents x length / 260; ``only``:
    just those of these fields (the rest as given). Unset kinds' values stay unset."""
    names = [n for n in (*CAR_LAMBDAS, *CAR_EXTENTS) if only is None or n in only]
    scaled = {
        n: lambda_from_paper(v, length) if n in CAR_LAMBDAS else v * length / PAPER_CAR_LENGTH
        for n in names
        if (v := getattr(model, n)) is not None
    }
    return dataclasses.replace(model, **scaled)


def _check_number(
    name: str,
    value: float,
    minimum: float | None = None,
    exclusive_minimum: float | None = None,
) -> None:
    """A valid config number: finite, not a bool, above the bound; else ConfigError."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{name} must be a finite number, got {value!r}")
    if minimum is not None and value < minimum:
        raise ConfigError(f"{name} must be >= {minimum:g}, got {value!r}")
    if exclusive_minimum is not None and value <= exclusive_minimum:
        raise ConfigError(f"{name} must be > {exclusive_minimum:g}, got {value!r}")
