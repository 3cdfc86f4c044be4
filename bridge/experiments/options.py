"""Each command's options as a frozen dataclass, built once from its parsed command line.

A parsed command line reaches here as ``(values, given)``: every option's value by its
argparse ``dest`` (defaults filled in) and the dests the user wrote. An option counts as
*given* when it was written, a flag on the command line or a ``--set`` item, whatever
its value: a variant (:mod:`bridge.core.variants`) refuses a given option that
contradicts it, and a ``--scenario`` refuses a given option its files give.

``bridge kinematic --set KEY=VALUE`` takes the keys of :mod:`bridge.sim.settings` that mean
something without a scenario (``STANDALONE``: the model keys, ``arrival_radius``,
``spawn_clearance``, ``walls``, ``route_hold``, ``policy``, ``variant`` and the policy
parameters), each the same as its flag; the scenario keys (``stay``, ``preset``,
``lambda_units``) are refused.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import types
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from bridge.core.config import ModelConfig, OutputConfig, PolicyConfig, RunConfig, WorldConfig
from bridge.core.errors import ConfigError, checked
from bridge.core.variants import get_variant
from bridge.policies import registry
from bridge.sim import settings
from bridge.sumo.launch import check_passthrough


def flag(dest: str) -> str:
    """The command-line flag of an option: ``grad_clip`` -> ``--grad-clip``."""
    return "--" + dest.replace("_", "-")


def output_config(values: Mapping, sets=()) -> OutputConfig:
    """The run-and-outputs flags (``out``, ``checkpoint_every``, ...) as an OutputConfig;
    a ``--set on_diverge=`` item among ``sets`` (the items as written) wins over the flag."""
    chosen = settings.typed(
        [i for i in settings.parse_sets(sets) if settings.section(i[0]) == "output"]
    )
    if "on_diverge" in chosen:
        value, origin = chosen["on_diverge"]
        checked(lambda: OutputConfig(on_diverge=value), origin)
        values = {**values, "on_diverge": value}
    return OutputConfig(
        out=values["out"],
        checkpoint_every=values["checkpoint_every"],
        keep_checkpoints=values["keep_checkpoints"],
        trace_every=values["trace_every"],
        quiet=values["quiet"],
        fcd_radius=values.get("fcd_radius", OutputConfig.fcd_radius),
        on_diverge=values.get("on_diverge", OutputConfig.on_diverge),
    )


def policy_config(name: str, params, origin: str = "--set") -> PolicyConfig:
    """The policy section: the policy ``name`` and its ``(key, value)`` parameters."""
    return registry.policy_config(name, list(params), origin)


def apply_variant(model: ModelConfig, name: str | None, explicit: Mapping) -> ModelConfig:
    """``model`` with the variant ``name``'s options (None: ``model`` itself).

    Args:
        explicit: option -> value of the model options the user gave; one that
            contradicts the variant is a ConfigError.
    """
    return model if name is None else get_variant(name).apply(model, dict(explicit))


# -- bridge kinematic ------------------------------------------------------------------


#: the options a ``--scenario`` gives from its files (its vTypes' bridge.* params, its
#: polygon, its car), so they cannot be given with it
SCENARIO_GIVES = (
    *(f.name for f in dataclasses.fields(WorldConfig) if f.name != "polygon"),
    *(f.name for f in dataclasses.fields(ModelConfig)),
    "preset",
    "resume",
    "variant",
    "policy",
)


@dataclass(frozen=True)
class KinematicOptions:
    """``bridge kinematic``'s command line.

    Attributes:
        config: the run the flags and ``--set`` items describe (variant and policy
            resolved); None with ``scenario``, whose files give it.
        output: the run-and-outputs flags.
        steps, seed: as given, or None where not given (a scenario's ``<end>`` and
            ``<seed>`` decide; ``config`` holds the defaults).
        variant: the variant the run uses (``--variant`` or ``--set variant=``).
        evaluate: also report the evaluation metrics (:mod:`bridge.sim.evaluation`).
        preset, on_arrival, scenario, resume: the flags as given (None: not given).
        sets: the ``--set`` items as written (a scenario resolves them itself).
        values: every flag's value by its dest, defaults filled in (a sweep's columns).
        given: the dests the user wrote.
    """

    config: RunConfig | None
    output: OutputConfig
    steps: int | None
    seed: int | None
    variant: str | None
    evaluate: bool
    preset: str | None
    on_arrival: str | None
    scenario: str | None
    resume: str | None
    sets: tuple[str, ...]
    values: Mapping[str, object]
    given: frozenset[str]


def check_kinematic(values: Mapping, given: frozenset) -> None:
    """The combinations ``bridge kinematic`` refuses (ConfigError, one line)."""
    if values["scenario"] is not None:
        for name in SCENARIO_GIVES:
            if name in given:
                raise ConfigError(
                    f"{flag(name)} cannot be combined with --scenario (its files give "
                    "it; override a bridge.* param with --set KEY=VALUE)"
                )
    if values["resume"] is not None and ({"policy", "variant"} & given or values["overrides"]):
        raise ConfigError(
            "--policy, --variant and --set cannot change a resumed run (it keeps "
            "the checkpoint's configuration)"
        )
    if values["resume"] is not None and values["preset"] is not None:
        raise ConfigError("--preset and --resume exclude each other (a checkpoint has its state)")
    if values["on_arrival"] is not None and values["preset"] is None:
        raise ConfigError("--on-arrival needs --preset (the random spawn redraws destinations)")


def kinematic_options(values: Mapping, given: frozenset) -> KinematicOptions:
    """``bridge kinematic``'s options from its parsed command line."""
    sets = tuple(values["overrides"])
    config, variant = None, None
    if values["scenario"] is None:
        config, variant = standalone_config(values, given, sets)
    return KinematicOptions(
        config=config,
        output=output_config(values, sets),
        steps=values["steps"] if "steps" in given else None,
        seed=values["seed"] if "seed" in given else None,
        variant=variant,
        evaluate=values["evaluate"],
        preset=values["preset"],
        on_arrival=values["on_arrival"],
        scenario=values["scenario"],
        resume=values["resume"],
        sets=sets,
        values=types.MappingProxyType(dict(values)),
        given=given,
    )


def standalone_sets(items, given: frozenset) -> dict[str, tuple[object, str]]:
    """``bridge kinematic``'s ``--set`` items: ``key -> (typed value, origin)``.

    Raises:
        ConfigError: a key of a scenario only, an unknown key or value, or a key also
            given as a flag.
    """
    items = settings.parse_sets(items, settings.STANDALONE)
    for key, _, origin in items:
        if key in given:
            raise ConfigError(f"{origin}: {flag(key)} gives it too; give it once")
    return settings.typed(items)


def standalone_config(values: Mapping, given: frozenset, sets=()) -> tuple[RunConfig, str | None]:
    """The standalone run the flags and ``--set`` items describe, and its variant.

    A ``--set`` item is the same as its flag: model keys (every ModelConfig field),
    ``arrival_radius``, ``spawn_clearance``, ``policy``, ``variant`` and the policy
    parameters.
    """
    chosen = standalone_sets(sets, given)
    model_kw = {f.name: values[f.name] for f in dataclasses.fields(ModelConfig) if f.name in values}
    model_kw.update(settings.checked_section(chosen, "model", lambda k, v: ModelConfig(**{k: v})))
    model = ModelConfig(**model_kw)
    variant = chosen["variant"][0] if "variant" in chosen else values["variant"]
    explicit = {k: v for k, v in model_kw.items() if k in given or k in chosen}
    model = apply_variant(model, variant, explicit)
    world_kw = {f.name: values[f.name] for f in dataclasses.fields(WorldConfig) if f.name in values}
    world_kw.update(
        settings.checked_section(chosen, "world", lambda k, v: WorldConfig(**{**world_kw, k: v}))
    )
    name = chosen["policy"][0] if "policy" in chosen else values["policy"]
    params = [(k, v) for k, (v, _) in chosen.items() if settings.section(k) == "param"]
    config = RunConfig(
        model,
        WorldConfig(**world_kw),
        output_config(values, sets),
        steps=values["steps"],
        seed=values["seed"],
        policy=policy_config(name, params),
    )
    return config, variant


# -- bridge run --------------------------------------------------------------------------


@dataclass(frozen=True)
class RunOptions:
    """``bridge run``'s command line.

    Attributes:
        scenario: the ``.sumocfg``.
        sets: the ``--set`` items as written (the scenario resolves them).
        steps, seed: as given, or None (the sumocfg decides).
        sumo_args: SUMO's own options (after ``--``).
    """

    scenario: str
    sets: tuple[str, ...]
    evaluate: bool
    gui: bool
    output: OutputConfig
    steps: int | None
    seed: int | None
    resume: str | None
    sumo_args: tuple[str, ...]
    given: frozenset[str]


def run_options(values: Mapping, given: frozenset) -> RunOptions:
    """``bridge run``'s options from its parsed command line.

    Raises:
        ConfigError: a pass-through option the sumocfg decides (:func:`check_passthrough`).
    """
    check_passthrough(values["sumo_args"])
    return RunOptions(
        scenario=values["config"],
        sets=tuple(values["overrides"]),
        evaluate=values["evaluate"],
        gui=values["gui"],
        output=output_config(values, values["overrides"]),
        steps=values["steps"] if "steps" in given else None,
        seed=values["seed"] if "seed" in given else None,
        resume=values["resume"],
        sumo_args=tuple(values["sumo_args"]),
        given=given,
    )


# -- the engine's commands ---------------------------------------------------------------


@dataclass(frozen=True)
class EngineOptions:
    """Where and how the sweep engine runs trials.

    Attributes:
        address: a Ray cluster (``auto``, ``ray://host:10001``); None: a local Ray.
        cpus: size of the local Ray, or the most CPUs used on a cluster (None: all).
        timeout: per-trial timeout in seconds, or None.
    """

    address: str | None = None
    cpus: int | None = None
    timeout: float | None = None

    def __post_init__(self) -> None:
        if self.cpus is not None and self.cpus < 1:
            raise ConfigError(f"--cpus must be >= 1, got {self.cpus}")
        if self.timeout is not None and not self.timeout > 0:
            raise ConfigError(f"--timeout must be > 0 seconds, got {self.timeout}")


def engine_options(values: Mapping) -> EngineOptions:
    return EngineOptions(values["address"], values["cpus"], values["timeout"])


@dataclass(frozen=True)
class SweepOptions:
    """``bridge sweep``'s command line: a spec (or the ``--bench`` speed case)."""

    spec: str | None
    out: str | None
    engine: EngineOptions
    quiet: bool
    bench: bool
    bench_rounds: int
    bench_trials: int
    bench_steps: int


def sweep_options(values: Mapping, given: frozenset) -> SweepOptions:
    o = SweepOptions(
        spec=values["spec"],
        out=values["out"],
        engine=engine_options(values),
        quiet=values["quiet"],
        bench=values["bench"],
        bench_rounds=values["bench_rounds"],
        bench_trials=values["bench_trials"],
        bench_steps=values["bench_steps"],
    )
    if o.bench and min(o.bench_trials, o.bench_steps, o.bench_rounds) < 1:
        raise ConfigError("--bench-rounds, --bench-trials and --bench-steps must be >= 1")
    if not o.bench and o.spec is None:
        raise ConfigError("give a SPEC.toml (or --bench)")
    return o


def _items(text: str) -> tuple[str, ...]:
    return tuple(x.strip() for x in text.split(",") if x.strip())


@dataclass(frozen=True)
class CompareOptions:
    """``bridge compare``'s command line.

    Attributes:
        policies, scenarios: the entries as listed.
        seeds: seeds 0 .. seeds - 1.
        steps: every run's steps, or None for each scenario's own length.
        sets: ``--set KEY=VALUE`` items for every run.
    """

    policies: tuple[str, ...]
    scenarios: tuple[str, ...]
    seeds: int
    steps: int | None
    out: str | None
    engine: EngineOptions
    quiet: bool
    sets: tuple[str, ...] = ()


def compare_options(values: Mapping, given: frozenset) -> CompareOptions:
    return CompareOptions(
        policies=_items(values["policies"]),
        scenarios=_items(values["scenarios"]),
        seeds=values["seeds"],
        steps=values["steps"],
        out=values["out"],
        engine=engine_options(values),
        quiet=values["quiet"],
        sets=tuple(values["overrides"]),
    )


@dataclass(frozen=True)
class ReproduceOptions:
    """``bridge reproduce``'s command line (``variants``: the names listed, or None)."""

    seeds: int
    steps: int
    n: int
    variants: tuple[str, ...] | None
    full_grid: bool
    jobs: int
    address: str | None
    out: str | None
    quiet: bool
    docs: bool = False
    only: tuple[str, ...] | None = None


def reproduce_options(values: Mapping, given: frozenset) -> ReproduceOptions:
    if min(values["seeds"], values["steps"], values["n"], values["jobs"]) < 1:
        raise ConfigError("--seeds, --steps, --n and --jobs must be positive")
    return ReproduceOptions(
        seeds=values["seeds"],
        steps=values["steps"],
        n=values["n"],
        variants=_items(values["variants"]) if values["variants"] else None,
        full_grid=values["full_grid"],
        jobs=values["jobs"],
        address=values["address"],
        out=values["out"],
        quiet=values["quiet"],
        docs=values["docs"],
        only=_items(values["only"]) if values["only"] else None,
    )


# -- bridge bench, bridge analyse --------------------------------------------------------


def fcd_radius(text: str) -> float | None:
    """``--fcd-radius``: metres >= 0, or ``all`` (None)."""
    if text == "all":
        return None
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is neither metres nor all") from None
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"{text!r}: metres must be >= 0")
    return value


@dataclass(frozen=True)
class BenchOptions:
    """``bridge bench``'s command line (``ns``: the particle counts, each >= 2)."""

    ns: tuple[int, ...]
    quick: bool
    json: Path | None
    fcd_rows: tuple[int, ...] = ()
    city: str = ""  # "", "cpu" or "instructions"
    city_files: tuple[Path, Path] | None = None  # (with learners, plain); None: generated
    city_steps: int | None = None


def bench_options(values: Mapping, given: frozenset) -> BenchOptions:
    text = values["n"]
    try:
        ns = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise ConfigError(f"--n takes comma-separated integers, got {text!r}") from None
    if not ns or min(ns) < 2:
        raise ConfigError(f"--n needs particle counts >= 2, got {text!r}")
    rows = values["fcd_rows"]
    try:
        fcd_rows = tuple(int(float(x)) for x in rows.split(",") if x.strip()) if rows else ()
    except ValueError:
        raise ConfigError(f"--fcd-rows takes comma-separated counts, got {rows!r}") from None
    if fcd_rows and min(fcd_rows) < 2000:
        raise ConfigError(f"--fcd-rows needs counts >= 2000 (one step of the city), got {rows!r}")
    city = values.get("city") or ""
    files = _city_files(values.get("city_files"))
    if (files or values.get("city_steps")) and not city:
        city = "cpu"
    if (fcd_rows or city) and "n" not in given:
        ns = ()
    json = Path(values["json"]) if values["json"] else None
    return BenchOptions(ns, values["quick"], json, fcd_rows, city, files, values.get("city_steps"))


def _city_files(text: str | None) -> tuple[Path, Path] | None:
    """``--city-files BRIDGE,PLAIN``: two existing sumocfgs."""
    if text is None:
        return None
    parts = [Path(x.strip()) for x in text.split(",")]
    if len(parts) != 2:
        raise ConfigError(
            f"--city-files takes two sumocfgs, the city with learners and without, got {text!r}"
        )
    for path in parts:
        if not path.is_file():
            raise ConfigError(f"--city-files: {path} is not a file")
    return parts[0], parts[1]


@dataclass(frozen=True)
class AnalyseOptions:
    """``bridge analyse``'s command line.

    Attributes:
        path: a run folder or an FCD file.
        out: the figure folder, or None (``<run>/analysis``; beside an FCD file,
            ``<name>-analysis``).
        vtypes: SUMO files with the FCD's vTypes.
        car_length, car_width: every body's size in the FCD's units, or None.
        pairs: ``learners`` (pairs with a learner in them) or ``all``.
        sumocfg: the scenario whose files hold the FCD's vTypes, or None.
    """

    path: Path
    out: Path | None
    encounters: int
    animate: bool
    stride: int
    vtypes: tuple[Path, ...]
    net: str | None
    car_length: float | None
    car_width: float | None
    pairs: str = "learners"
    sumocfg: Path | None = None


def analyse_options(values: Mapping, given: frozenset) -> AnalyseOptions:
    return AnalyseOptions(
        path=Path(values["path"]),
        out=Path(values["out"]) if values["out"] else None,
        encounters=values["encounters"],
        animate=values["animate"],
        stride=values["stride"],
        vtypes=tuple(Path(f) for f in (values["vtypes"] or "").split(",") if f),
        net=values["net"],
        pairs=values["pairs"],
        sumocfg=Path(values["sumocfg"]) if values["sumocfg"] else None,
        car_length=values["car_length"],
        car_width=values["car_width"],
    )
