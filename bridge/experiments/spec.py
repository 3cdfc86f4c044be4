"""The sweep specification (``bridge sweep SPEC.toml``): parsed and validated once, expanded
into trials before any trial starts.

The valid keys are not listed here: they are read off the command-line definitions
(:mod:`bridge.experiments.flags`), so a flag added to ``bridge kinematic`` (or a key added
to :mod:`bridge.sim.settings`) is a sweep key at once. A kinematic trial's keys are the
``bridge kinematic`` flags with underscores (``trace_every``); a SUMO trial (``scenario =
"....sumocfg"``) takes the scenario keys (:data:`bridge.sim.settings.KEYS`) and ``bridge
run``'s run flags (``steps``, ``seed``, ``trace_every``, ``checkpoint_every``). Every
value is checked the way the command would check it (its argparse type and choices, then
the command's options and their configuration dataclasses), one key at a time so that
the message names it.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import itertools
import json
import math
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import numpy as np

from bridge.core.config import OutputConfig
from bridge.core.errors import ConfigError, checked
from bridge.experiments import flags
from bridge.experiments.options import KinematicOptions
from bridge.model.metrics import RunMetrics
from bridge.sim.presets import SIZE, get_preset
from bridge.sim.settings import KEYS, STANDALONE, section
from bridge.sumo.scenario import load_scenario, resolve

#: Flags of the commands that a sweep sets itself, never a spec key.
RESERVED = frozenset(
    {
        "out",
        "resume",
        "quiet",
        "command",
        "gui",
        "config",
        "overrides",
        "sumo_args",
        "help",
    }
)
SECTIONS = ("base", "grid", "random", "search")
TOP_LEVEL = ("timeout_s",)
SEEDS_ALIAS = "seeds"
OBJECTIVE_MODES = ("min", "max")
#: A search point's share of trials that diverged: a metric a search may constrain or optimise.
DIVERGED_SHARE = "diverged_share"
CONSTRAINT = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(<=|>=)\s*(\S+)\s*$")


def command_actions(command: str) -> dict[str, argparse.Action]:
    """``dest -> action`` of a subcommand's flags, less the ones a sweep sets itself."""
    return {
        a.dest: a
        for a in flags.command_parser(command)._actions
        if a.dest not in RESERVED and a.option_strings
    }


def kinematic_keys() -> dict[str, argparse.Action]:
    """The keys of a kinematic trial: ``bridge kinematic``'s flags."""
    return command_actions("kinematic")


def sumo_keys() -> tuple[dict[str, argparse.Action], frozenset[str]]:
    """The keys of a SUMO trial: ``bridge run``'s run flags and the scenario keys."""
    return command_actions("run"), frozenset(KEYS)


def metric_names() -> tuple[str, ...]:
    """The summary metrics (``RunMetrics.summary()``'s keys) a search may name."""
    return tuple(RunMetrics().summary())


@dataclass(frozen=True)
class Range:
    """A sampled axis: ``low``..``high`` (``log``, ``integer``) or one of ``choices``."""

    low: float | None = None
    high: float | None = None
    log: bool = False
    integer: bool = False
    choices: tuple = ()

    def endpoints(self) -> tuple:
        return self.choices if self.choices else (self.low, self.high)

    def sample(self, rng: np.random.Generator):
        if self.choices:
            return self.choices[int(rng.integers(len(self.choices)))]
        if self.integer:
            if self.log:
                x = math.exp(rng.uniform(math.log(self.low - 0.5), math.log(self.high + 0.5)))
                return int(min(max(round(x), self.low), self.high))
            return int(rng.integers(self.low, self.high + 1))
        if self.log:
            return float(math.exp(rng.uniform(math.log(self.low), math.log(self.high))))
        return float(rng.uniform(self.low, self.high))


@dataclass(frozen=True)
class Search:
    """``[search]``: Optuna over ``space``; each point's objective is the mean over its grid
    trials (e.g. seeds)."""

    metrics: tuple[str, ...]
    modes: tuple[str, ...]
    trials: int
    seed: int
    sampler: str
    constraints: tuple[tuple[str, str, float], ...]
    space: dict[str, Range]
    concurrency: int | None


@dataclass(frozen=True)
class Spec:
    """A parsed sweep: ``[base]`` keys, ``[grid]`` axes (lists of values or of
    :class:`Bundle`), ``[random]`` ranges with their sample count and seed, ``[search]``;
    :func:`expand` turns it into trials."""

    path: Path
    base: dict
    grid: dict[str, list]
    random: dict[str, Range]
    samples: int
    random_seed: int
    search: Search | None
    timeout_s: float | None

    @property
    def axes(self) -> tuple[str, ...]:
        """The keys that vary: grid, random and search keys, in spec order."""
        keys = list(self.grid) + list(self.random)
        if self.search is not None:
            keys += list(self.search.space)
        return tuple(keys)


@dataclass(frozen=True)
class Trial:
    """One run of a sweep.

    Attributes:
        name: its folder under the sweep's ``--out`` (unique per configuration).
        keys: the spec keys that were given (base, axes), scenario excluded.
        scenario: path of the ``.sumocfg`` (a SUMO trial) or None (kinematic).
        resolved: every configuration key with its resolved value (the results columns).
        labels: extra results columns (e.g. ``variant``, ``point``), not configuration.
    """

    name: str
    keys: dict
    scenario: str | None = None
    resolved: dict = field(default_factory=dict)
    labels: dict = field(default_factory=dict)

    @property
    def kind(self) -> str:
        return "kinematic" if self.scenario is None else "sumo"


def _as_text(value) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    return repr(value) if isinstance(value, float) else str(value)


def _coerce(key: str, value, action: argparse.Action, where: str):
    """One value through its flag's argparse type and choices."""
    if isinstance(value, dict | list):
        raise ConfigError(f"{where}: {key} takes one value, got {value!r}")
    if action.nargs == 0:  # store_true
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: {key} takes true or false, got {value!r}")
        return value
    if isinstance(value, bool):
        raise ConfigError(f"{where}: {key} takes a value, not {value!r}")
    try:
        v = action.type(_as_text(value)) if action.type else _as_text(value)
    except (ValueError, TypeError, argparse.ArgumentTypeError) as e:
        raise ConfigError(f"{where}: {key} = {value!r}: {e}") from None
    if action.choices is not None and v not in action.choices:
        choices = ", ".join(str(c) for c in action.choices)
        raise ConfigError(f"{where}: {key} = {value!r} is not one of {choices}")
    return v


def flags_to_keys(flags: Sequence[str], command: str = "kinematic") -> dict:
    """``["--lambda1", "1e7", "--quiet"]`` -> ``{"lambda1": 1e7, ...}`` (flags given only)."""
    by_flag = {s: a for a in command_actions(command).values() for s in a.option_strings}
    out, i = {}, 0
    while i < len(flags):
        a = by_flag.get(flags[i])
        if a is None:
            raise ConfigError(f"unknown flag {flags[i]!r} of bridge {command}")
        if a.nargs == 0:
            out[a.dest], i = True, i + 1
        else:
            if i + 1 >= len(flags):
                raise ConfigError(f"flag {flags[i]} needs a value")
            out[a.dest], i = _coerce(a.dest, flags[i + 1], a, "flags"), i + 2
    return out


def keys_to_flags(keys: Mapping, actions: Mapping[str, argparse.Action]) -> list[str]:
    """The inverse: the command line of a trial's keys (floats by repr, exact); a key that
    is no flag but a key of the ``--set`` grammar (:mod:`bridge.sim.settings`, e.g. the
    kinds' ``wall_lambda1``) as ``--set KEY=VALUE``."""
    argv = []
    for key, value in keys.items():
        a = actions.get(key)
        if a is None:
            argv += ["--set", f"{key}={_as_text(value)}"]
            continue
        if a.nargs == 0:
            if value:
                argv.append(a.option_strings[-1])
        else:
            argv += [a.option_strings[-1], _as_text(value)]
    return argv


def kinematic_options(keys: Mapping, where: str, check: bool = True) -> KinematicOptions:
    """A kinematic trial's keys as ``bridge kinematic``'s options, each value through its
    flag's type and choices first (``check``: the combinations the command refuses too).

    Raises:
        ConfigError: ``where: ...`` naming the key or the configuration field.
    """
    actions = kinematic_keys()
    for key, value in keys.items():
        if key in actions:
            _coerce(key, value, actions[key], where)
        elif key not in KEYS or section(key) not in STANDALONE:
            raise ConfigError(
                f"{where}: unknown key {key!r} (bridge kinematic flags: "
                f"{', '.join(sorted(actions))}; a --set key; or scenario)"
            )
    argv = keys_to_flags(keys, actions)
    return checked(lambda: flags.parse_command("kinematic", argv, check), where)


def resolve_kinematic(keys: Mapping, where: str = "spec") -> dict:
    """Validate a kinematic trial's keys as ``bridge kinematic`` would; every flag's
    resolved value (defaults filled in).

    Raises:
        ConfigError: naming the key (or the configuration field) that is wrong.
    """
    for key, value in keys.items():  # one at a time: the message names the key
        try:
            kinematic_options({key: value}, key, check=False)
        except ConfigError as e:
            text = str(e).removeprefix(f"{key}: ")
            named = text if text.startswith(key) else f"{key} = {value!r}: {text}"
            raise ConfigError(f"{where}: {named}") from None
    o = kinematic_options(keys, where)
    resolved = {k: o.values[k] for k in kinematic_keys()}
    resolved.update({k: v for k, v in keys.items() if k not in resolved})  # --set keys
    # the columns say what the run uses: a variant sets model options, a preset its world
    model = dataclasses.asdict(o.config.model)
    resolved.update({k: v for k, v in model.items() if k in resolved})
    if o.preset is not None:
        resolved.update(n=get_preset(o.preset).n, size=SIZE)
    return resolved


def resolve_sumo(scenario: str, keys: Mapping, where: str = "spec") -> dict:
    """Validate a SUMO trial as ``bridge run`` would (the scenario is read, SUMO not
    started); the resolved model and world keys plus the run flags.

    Raises:
        ConfigError: naming the key, or the scenario file that cannot be read.
    """
    run_actions, scenario_keys = sumo_keys()
    run_flags, overrides = {}, []
    for key, value in keys.items():
        if key in run_actions:
            run_flags[key] = _coerce(key, value, run_actions[key], where)
        elif key in scenario_keys:
            if isinstance(value, dict | list | bool):
                raise ConfigError(f"{where}: {key} takes one value, got {value!r}")
            overrides.append(f"{key}={_as_text(value)}")
        else:
            known = sorted(set(run_actions) | scenario_keys)
            raise ConfigError(
                f"{where}: unknown key {key!r} for a SUMO scenario (known: {', '.join(known)})"
            )
    output = OutputConfig(
        trace_every=run_flags.get("trace_every", 1),
        checkpoint_every=run_flags.get("checkpoint_every", 0),
    )
    run = checked(
        lambda: resolve(
            _load_scenario(scenario),
            overrides,
            seed=run_flags.get("seed"),
            steps=run_flags.get("steps"),
            output=output,
        ),
        where,
    )
    c = run.config
    out = {f.name: getattr(c.model, f.name) for f in dataclasses.fields(c.model)}
    out.update(
        {
            k: getattr(c.world, k)
            for k in ("n", "car_length", "car_width", "arrival_radius", "spawn_clearance")
        }
    )
    out.update(
        steps=c.steps,
        seed=c.seed,
        trace_every=output.trace_every,
        checkpoint_every=output.checkpoint_every,
        stay=run.stay,
        preset=None if run.preset is None else run.preset.get("name"),
    )
    # the scenario keys given that no column says (variant, policy): as given
    out.update({k: v for k, v in keys.items() if k not in out and k not in run_actions})
    return out


@cache
def _load_scenario(path: str):
    return load_scenario(path)


def resolve_trial_keys(
    keys: Mapping, where: str, spec_path: Path = Path("spec.toml")
) -> tuple[str | None, dict, dict]:
    """Split ``scenario`` off and validate: (absolute scenario path, keys, resolved keys)."""
    keys = dict(keys)
    scenario = keys.pop("scenario", None)
    if scenario is None:
        return None, keys, resolve_kinematic(keys, where)
    if not isinstance(scenario, str):
        raise ConfigError(f"{where}: scenario must be a path to a .sumocfg, got {scenario!r}")
    scenario = str(_scenario_path(scenario, spec_path))
    return scenario, keys, resolve_sumo(scenario, keys, where)


def trial_name(keys: Mapping, scenario: str | None, axes: Sequence[str]) -> str:
    """Readable (the axis values) and unique (a hash of every key) folder name."""
    blob = json.dumps({"scenario": scenario, **keys}, sort_keys=True, default=str)
    digest = hashlib.sha1(blob.encode()).hexdigest()[:10]
    parts = []
    for k in axes:
        if k == "scenario" and scenario is not None:
            parts.append(Path(scenario).stem)
        elif k in keys:
            v = keys[k]
            parts.append(f"{k}-{v:g}" if isinstance(v, float) else f"{k}-{_as_text(v)}")
    readable = re.sub(r"[^A-Za-z0-9._=+-]+", "_", "_".join(parts))[:80]
    return f"{readable}-{digest}" if readable else digest


def _range(key: str, value, where: str) -> Range:
    if not isinstance(value, dict):
        raise ConfigError(
            f"{where}: {key} must be a table {{low = ..., high = ..., log = "
            f"false}} or {{choices = [...]}}, got {value!r}"
        )
    unknown = set(value) - {"low", "high", "log", "choices"}
    if unknown:
        raise ConfigError(
            f"{where}: {key}: unknown field(s) {', '.join(sorted(unknown))} "
            "(low, high, log, choices)"
        )
    if "choices" in value:
        if set(value) != {"choices"}:
            raise ConfigError(f"{where}: {key}: choices excludes low, high and log")
        c = value["choices"]
        if not isinstance(c, list) or not c:
            raise ConfigError(f"{where}: {key}: choices must be a non-empty list")
        return Range(choices=tuple(c))
    if "low" not in value or "high" not in value:
        raise ConfigError(f"{where}: {key} needs low and high (or choices)")
    low, high, log = value["low"], value["high"], value.get("log", False)
    for name, v in (("low", low), ("high", high)):
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ConfigError(f"{where}: {key}: {name} must be a finite number, got {v!r}")
    if not isinstance(log, bool):
        raise ConfigError(f"{where}: {key}: log must be true or false, got {log!r}")
    if not low < high:
        raise ConfigError(f"{where}: {key}: low must be < high, got {low!r} .. {high!r}")
    if log and low <= 0:
        raise ConfigError(f"{where}: {key}: a log range needs low > 0, got {low!r}")
    integer = isinstance(low, int) and isinstance(high, int)
    return Range(low=low, high=high, log=log, integer=integer)


def _int(table: dict, key: str, where: str, default: int | None, minimum: int) -> int | None:
    v = table.get(key, default)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
        raise ConfigError(f"{where}: {key} must be an integer >= {minimum}, got {v!r}")
    return v


def _space(table: dict, where: str) -> dict[str, Range]:
    space = table.get("space", {})
    if not isinstance(space, dict) or not space:
        raise ConfigError(f"{where}: needs a non-empty [{where}.space] table of ranges")
    return {k: _range(k, v, f"{where}.space") for k, v in space.items()}


def _search(table: dict) -> Search:
    known = {"metric", "mode", "trials", "seed", "sampler", "constraints", "space", "concurrency"}
    unknown = set(table) - known
    if unknown:
        raise ConfigError(
            f"search: unknown key(s) {', '.join(sorted(unknown))} "
            f"(known: {', '.join(sorted(known))})"
        )
    names = (*metric_names(), DIVERGED_SHARE)
    metric = table.get("metric")
    metrics = (metric,) if isinstance(metric, str) else tuple(metric or ())
    if not metrics or not all(isinstance(m, str) for m in metrics) or len(metrics) > 2:
        raise ConfigError(f"search: metric must name one or two metrics, got {metric!r}")
    for m in metrics:
        if m not in names:
            raise ConfigError(
                f"search: metric {m!r} is not a summary metric (known: {', '.join(names)})"
            )
    mode = table.get("mode", "min")
    modes = (mode,) * len(metrics) if isinstance(mode, str) else tuple(mode)
    if len(modes) != len(metrics) or any(m not in OBJECTIVE_MODES for m in modes):
        raise ConfigError(f"search: mode must be min or max per metric, got {mode!r}")
    sampler = table.get("sampler", "tpe")
    if sampler not in ("tpe", "random", "nsga2"):
        raise ConfigError(f"search: sampler must be tpe, random or nsga2, got {sampler!r}")
    raw = table.get("constraints", [])
    if not isinstance(raw, list):
        raise ConfigError(
            f'search: constraints must be a list like ["share_arrived >= 0.9"], got {raw!r}'
        )
    constraints = []
    for c in raw:
        m = CONSTRAINT.match(c) if isinstance(c, str) else None
        if m is None:
            raise ConfigError(f"search: constraint {c!r} is not 'METRIC <= NUMBER' or '>='")
        if m.group(1) not in names:
            raise ConfigError(f"search: constraint {c!r}: {m.group(1)!r} is not a summary metric")
        try:
            bound = float(m.group(3))
        except ValueError:
            raise ConfigError(f"search: constraint {c!r}: {m.group(3)!r} is not a number") from None
        constraints.append((m.group(1), m.group(2), bound))
    return Search(
        metrics=metrics,
        modes=modes,
        trials=_int(table, "trials", "search", None, 1) or 0,
        seed=_int(table, "seed", "search", 0, 0),
        sampler=sampler,
        constraints=tuple(constraints),
        space=_space(table, "search"),
        concurrency=_int(table, "concurrency", "search", None, 1),
    )


def load_spec(path: str | Path) -> Spec:
    """Read and validate a spec file; every trial it names is checked here.

    Raises:
        ConfigError: one line naming the file and the key.
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as e:
        raise ConfigError(f"cannot read spec {path}: {e.strerror}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(f"spec {path} is not valid TOML: {e}") from None
    try:
        spec = parse_spec(data, path)
        for space in (spec.random, spec.search.space if spec.search else {}):
            for point in corners(space):  # the ends of every range, named in the message
                for _ in expand(spec, extra=point):
                    pass
        if spec.search is None:
            for _ in expand(spec):  # every trial validated before any runs
                pass
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None
    return spec


def parse_spec(data: dict, path: Path = Path("spec.toml")) -> Spec:
    """The spec's tables -> a :class:`Spec` (structure only; :func:`expand` checks values)."""
    unknown = set(data) - set(SECTIONS) - set(TOP_LEVEL)
    if unknown:
        raise ConfigError(
            f"unknown section or key(s) {', '.join(sorted(unknown))} "
            f"(sections: {', '.join(SECTIONS)}; top-level: "
            f"{', '.join(TOP_LEVEL)})"
        )
    for s in SECTIONS:
        if s in data and not isinstance(data[s], dict):
            raise ConfigError(f"{s} must be a table [{s}]")
    base = dict(data.get("base", {}))
    grid = {}
    for key, values in data.get("grid", {}).items():
        if key == SEEDS_ALIAS:
            key = "seed"
            if isinstance(values, int) and not isinstance(values, bool):
                if values < 1:
                    raise ConfigError(f"grid: seeds = {values!r} must be >= 1 (seeds 0..N-1)")
                values = list(range(values))
        if not isinstance(values, list) or not values:
            raise ConfigError(f"grid: {key} must be a non-empty list, got {values!r}")
        if key in grid:
            raise ConfigError("grid: seed and seeds name the same axis; give one")
        if len({json.dumps(v, sort_keys=True) for v in values}) != len(values):
            raise ConfigError(f"grid: {key} repeats a value")
        if any(isinstance(v, dict) for v in values):
            values = _bundles(key, values)
        grid[key] = values
    rnd = dict(data.get("random", {}))
    random, samples, random_seed = {}, 0, 0
    if rnd:
        unknown = set(rnd) - {"samples", "seed", "space"}
        if unknown:
            raise ConfigError(
                f"random: unknown key(s) {', '.join(sorted(unknown))} (samples, seed, space)"
            )
        samples = _int(rnd, "samples", "random", None, 1)
        if samples is None:
            raise ConfigError("random: samples (an integer >= 1) is required")
        random_seed = _int(rnd, "seed", "random", 0, 0)
        random = _space(rnd, "random")
    search = _search(data["search"]) if "search" in data else None
    if search is not None and random:
        raise ConfigError("random and search exclude each other (search samples its own space)")
    if search is not None and not search.trials:
        raise ConfigError("search: trials (an integer >= 1) is required")
    plain = {k: v for k, v in grid.items() if not isinstance(v[0], Bundle)}
    inner = {k: None for v in grid.values() if isinstance(v[0], Bundle) for b in v for k in b.keys}
    sections = [("base", base), ("grid", plain), ("grid bundles", inner), ("random", random)]
    if search is not None:
        sections.append(("search.space", search.space))
    seen: dict[str, str] = {}
    for name, table in sections:
        for key in table:
            if key in seen:
                raise ConfigError(f"{name}: {key} is also given in {seen[key]}")
            seen[key] = name
    timeout = data.get("timeout_s")
    if timeout is not None and (
        isinstance(timeout, bool) or not isinstance(timeout, int | float) or not timeout > 0
    ):
        raise ConfigError(f"timeout_s must be a number > 0 (seconds), got {timeout!r}")
    return Spec(
        path,
        base,
        grid,
        random,
        samples,
        random_seed,
        search,
        None if timeout is None else float(timeout),
    )


@dataclass(frozen=True)
class Bundle:
    """One value of a bundle axis: several keys set together (``lambda1 = lambda2``, a
    named variant); ``label`` is the axis's column value."""

    label: str
    keys: dict


def _bundles(axis: str, values: list) -> list[Bundle]:
    """``[{label = "paper"}, {label = "stabilised", inputs = "log1p", ...}]`` -> bundles."""
    if axis in kinematic_keys() or axis in KEYS or axis == "scenario":
        raise ConfigError(
            f"grid: {axis} is a key; a bundle axis (a list of tables) needs a "
            "name of its own, e.g. setting"
        )
    out = []
    for v in values:
        if not isinstance(v, dict):
            raise ConfigError(
                f"grid: {axis} mixes tables and values; a bundle axis is a list of tables"
            )
        keys = {k: x for k, x in v.items() if k != "label"}
        label = v.get("label", ",".join(f"{k}={_as_text(x)}" for k, x in keys.items()) or "base")
        if not isinstance(label, str):
            raise ConfigError(f"grid: {axis}: label must be a string, got {label!r}")
        out.append(Bundle(label, keys))
    if len({b.label for b in out}) != len(out):
        raise ConfigError(f"grid: {axis} repeats a label")
    return out


def random_points(spec: Spec) -> list[dict]:
    """``samples`` draws of the random axes (own generator seeded by ``[random] seed``)."""
    if not spec.random:
        return [{}]
    rng = np.random.default_rng(spec.random_seed)
    return [{k: r.sample(rng) for k, r in spec.random.items()} for _ in range(spec.samples)]


def corners(space: Mapping[str, Range]) -> list[dict]:
    """Every endpoint (or choice) of each sampled axis, the others at their first: what
    validation must accept before a sweep may start."""
    first = {k: r.endpoints()[0] for k, r in space.items()}
    return [{**first, k: v} for k, r in space.items() for v in r.endpoints()]


def expand(spec: Spec, extra: Mapping | None = None, labels: Mapping | None = None) -> list[Trial]:
    """base x grid x random (x one search point ``extra``) -> validated trials, in order."""
    grid_keys = list(spec.grid)
    trials, names = [], set()
    for point in random_points(spec) if extra is None else [dict(extra)]:
        for combo in itertools.product(*(spec.grid[k] for k in grid_keys)):
            keys, bundle_labels = dict(spec.base), {}
            for k, v in zip(grid_keys, combo, strict=True):
                if isinstance(v, Bundle):
                    keys.update(v.keys)
                    bundle_labels[k] = v.label
                else:
                    keys[k] = v
            keys.update(point)
            shown = {**{k: v for k, v in keys.items() if k in spec.axes}, **bundle_labels}
            where = (
                "trial " + ", ".join(f"{k}={_as_text(v)}" for k, v in shown.items())
                if spec.axes
                else "base"
            )
            scenario, run_keys, resolved = resolve_trial_keys(keys, where, spec.path)
            name = trial_name({**run_keys, **bundle_labels}, scenario, spec.axes)
            if name in names:
                continue  # random draws of a choice can repeat: one trial per configuration
            names.add(name)
            resolved = {**resolved, **({"scenario": scenario} if scenario else {})}
            trials.append(
                Trial(name, run_keys, scenario, resolved, {**bundle_labels, **(labels or {})})
            )
    return trials


def _scenario_path(scenario: str, spec_path: Path) -> Path:
    """Relative to the working directory, else to the spec's folder; absolute, so that
    every Ray worker finds it."""
    p = Path(scenario)
    if not p.is_absolute() and not p.exists() and (spec_path.parent / p).exists():
        p = spec_path.parent / p
    return p.resolve()
