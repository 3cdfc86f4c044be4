"""``python -m bridge compare``: policies x scenarios x seeds on paired worlds, one table.

Compare is a front end on the sweep engine (:func:`bridge.experiments.sweep.run_trials`):
:func:`expand`
turns the grid into :class:`Trial` points, each point is one ``bridge kinematic`` run whose
flags are :meth:`Trial.keys` (:func:`engine_trial` makes it an engine trial), and the
engine runs them in Ray workers, one folder per trial under ``--out``, resumable (a rerun
into the same ``--out`` skips finished trials; a crashed trial is a ``failed`` row and the
rest goes on). :func:`compare` then writes, from the engine's rows, ``results.parquet``
(the engine's: one row per trial), ``table.md`` (mean +- sd over seeds per scenario x
policy) and ``compare.png``.

Scenarios (model units, the paper's car and arrival radius):

- ``polygon``: the paper's world (N = 50, square of side 5000, random spawn and redrawn
  destinations from the seed), 3000 steps.
- ``head-on``, ``three-way``, ``alone``: the encounter presets of Fig. 1, each car leaving at
  its first destination (``--on-arrival leave``), for twice the free-flow time of the
  longest trip.
- ``circle-12``, ``circle-24``, ``cross-2x5``: :mod:`bridge.sim.benchmarks`.
- ``doorway``, ``l-square``, ``pillars``: the walled worlds of :mod:`bridge.sim.rooms`
  (their runs also count learner-steps outside the area and wall contacts,
  :mod:`bridge.model.walls`; the other worlds have no walls and show n/a there).
- a path ending in ``.sumocfg``: the user's SUMO scenario, each point a ``bridge run`` of
  it (the engine's SUMO trial: its learners driven by the entry, SUMO's traffic as the
  scenario has it, the sumocfg's length unless ``--steps``); its table adds the
  learner-SUMO vehicle and learner-person collision events.

A policy entry is a policy (:data:`bridge.policies.registry.POLICIES`) or a learned-model variant
(:data:`bridge.core.variants.VARIANTS`, e.g. ``stabilised``). Seed s gives the same spawns and
destinations under every policy (the world stream does not depend on the policy).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bridge.analysis.figures import plt
from bridge.core.config import ModelConfig, PolicyConfig, RunConfig, WorldConfig
from bridge.core.errors import ConfigError
from bridge.core.variants import VARIANTS
from bridge.experiments.catalogue import LEAVING_PRESETS, compare_scenarios
from bridge.experiments.flags import EXIT_FAILED, EXIT_INTERRUPTED
from bridge.experiments.options import CompareOptions
from bridge.experiments.spec import Trial as SweepTrial
from bridge.experiments.spec import resolve_trial_keys, trial_name
from bridge.experiments.sweep import (
    counts_line,
    interrupted,
    run_trials,
    status_counts,
    warnings_once,
)
from bridge.policies.registry import POLICIES, build
from bridge.sim import settings
from bridge.sim.benchmarks import steps_for
from bridge.sim.presets import get_preset
from bridge.sim.recording import atomic_write_bytes
from bridge.sim.runner import default_out

POLYGON_STEPS = 3000
TRACE_EVERY = 10  # the runs' folders keep every 10th step (the table needs none)

#: (column, summary key, format) of table.md, in order
COLUMNS = (
    ("collision events / 1000 car-steps", "collision_events_per_1000", "{:.3f}"),
    ("events after spawn", "collision_events_after_spawn", "{:.1f}"),
    ("overlap pair-steps after spawn", "overlap_pair_steps_after_spawn", "{:.1f}"),
    ("overlap pair-steps / 1000", "overlap_pair_steps_per_1000", "{:.1f}"),
    ("min distance", "min_centre_distance", "{:.0f}"),
    ("near-miss pair-steps / 1000", "near_miss_pair_steps_per_1000", "{:.1f}"),
    ("arrivals", "arrivals", "{:.1f}"),
    ("trip-time ratio", "trip_time_ratio", "{:.2f}"),
    ("path-length ratio", "path_length_ratio", "{:.2f}"),
    ("deadlocked bodies (ever)", "deadlocked_bodies", "{:.1f}"),
    ("deadlocked at end", "deadlocked_at_end", "{:.1f}"),
    ("all-arrived ratio", "all_arrived_ratio", "{:.2f}"),
    ("steps outside area", "steps_outside_area", "{:.1f}"),
    ("wall contact events", "wall_contact_events", "{:.1f}"),
)
#: the columns a SUMO scenario's table adds
SUMO_COLUMNS = (
    ("learner-vehicle events", "vehicle_collision_events", "{:.1f}"),
    ("learner-person events", "person_collision_events", "{:.1f}"),
)
SUMOCFG = ".sumocfg"


@dataclass(frozen=True)
class Trial:
    """One run of the grid.

    Attributes:
        policy: the entry as listed (a policy name or a variant name).
        scenario: a scenario name or a ``.sumocfg`` path (module docstring).
        seed: the run's seed.
        steps: total steps, or None for the scenario's own length.
        sets: ``(key, value)`` settings of the run (``--set``, typed), none the grid sets.
    """

    policy: str
    scenario: str
    seed: int
    steps: int | None = None
    sets: tuple[tuple[str, object], ...] = ()

    def keys(self) -> dict:
        """The run as ``bridge kinematic`` keys (flag names with underscores): the entry
        as ``policy`` or ``variant``, the scenario as ``preset`` (``on_arrival`` for the
        encounter presets), ``steps``, ``seed``, ``evaluate`` and a thinned trace; for a
        ``.sumocfg``, a SUMO trial's: the entry, ``scenario``, ``steps`` if given, the rest
        alike."""
        resolve_entry(self.policy)
        keys = {"variant": self.policy} if self.policy in VARIANTS else {"policy": self.policy}
        # the metrics are taken every step whatever the trace keeps (test_compare)
        run = {"seed": self.seed, "evaluate": True, "trace_every": TRACE_EVERY}
        run.update(self.sets)
        if self.scenario.endswith(SUMOCFG):
            keys["scenario"] = self.scenario
            if self.steps is not None:
                keys["steps"] = self.steps
            return {**keys, **run}
        steps = POLYGON_STEPS
        if self.scenario != "polygon":
            p = get_preset(self.scenario)
            keys["preset"] = self.scenario
            steps = p.steps
            if self.scenario in LEAVING_PRESETS:
                keys["on_arrival"] = "leave"
                layout, _ = p.place(resolve_entry(self.policy)[0], self.seed)
                steps = steps_for(float(np.max(np.hypot(*(layout.dest - layout.r).T))))
        return {**keys, "steps": self.steps or steps, **run}


def resolve_entry(entry: str) -> tuple[ModelConfig, PolicyConfig]:
    """A ``--policies`` entry: a variant (learned with its options) or a policy."""
    if entry in VARIANTS:
        return VARIANTS[entry].apply(ModelConfig()), PolicyConfig("learned")
    if entry in POLICIES:
        return ModelConfig(), PolicyConfig(entry)
    raise ConfigError(f"unknown policy {entry!r} (valid: {', '.join([*POLICIES, *VARIANTS])})")


def check_libraries(policies: list[str]) -> None:
    """Build every entry's policy once, so that a policy whose library failed to import
    is one line before any trial runs (ConfigError naming the package)."""
    for entry in dict.fromkeys(policies):
        model, policy = resolve_entry(entry)
        build(RunConfig(model, WorldConfig(), policy=policy))


#: the keys every grid point sets itself: ``--set`` may not give them
GRID_KEYS = frozenset(
    ("policy", "variant", "preset", "scenario", "steps", "seed", "evaluate", "on_arrival")
)


def expand(
    policies: list[str],
    scenarios: list[str],
    seeds: list[int],
    steps: int | None = None,
    sets=(),
) -> list[Trial]:
    """The grid as trials (scenario-major, then policy, then seed), every entry checked;
    ``sets``: ``--set KEY=VALUE`` items for every trial (each trial's run checks them as
    its command does).

    Raises:
        ConfigError: an unknown entry or scenario, a malformed or unknown ``--set`` item,
            or one the grid sets itself.
    """
    for p in policies:
        resolve_entry(p)
    items = tuple((k, v) for k, (v, _) in settings.typed(settings.parse_sets(sets)).items())
    for key, _ in items:
        if key in GRID_KEYS:
            raise ConfigError(f"--set {key}: bridge compare sets it for every run itself")
    known = compare_scenarios()
    for s in scenarios:
        if s not in known and not s.endswith(SUMOCFG):
            valid = ", ".join([*known, f"a path to a {SUMOCFG}"])
            raise ConfigError(f"unknown scenario {s!r} (valid: {valid})")
    return [Trial(p, s, seed, steps, items) for s in scenarios for p in policies for seed in seeds]


def engine_trial(trial: Trial) -> SweepTrial:
    """The sweep engine's trial for a grid point: ``bridge kinematic`` with
    :meth:`Trial.keys`, validated as a spec's trial is; labelled with the entry and the
    scenario (the results' ``policy`` and ``scenario`` columns)."""
    keys = trial.keys()
    where = f"compare {trial.scenario} {trial.policy} seed {trial.seed}"
    scenario, run_keys, resolved = resolve_trial_keys(keys, where)
    labels = {"scenario": trial.scenario, "policy": trial.policy}
    name = trial_name({**run_keys, **labels}, scenario, ("scenario", "policy", "seed"))
    return SweepTrial(name, run_keys, scenario, resolved, labels)


def mean_sd(values) -> tuple[float, float, int]:
    """Mean and sample sd over the finite values, and how many were finite."""
    x = np.array([v for v in values if v is not None and math.isfinite(float(v))], float)
    if not len(x):
        return math.nan, math.nan, 0
    return float(x.mean()), float(x.std(ddof=1)) if len(x) > 1 else 0.0, len(x)


def table(rows: list[dict], sets=()) -> str:
    """``table.md``: per scenario, one line per policy, mean +- sd over seeds (k/n where
    only k of n seeds have a value, e.g. no trip completed, or the run failed or timed
    out: those are listed under the scenario's table with their message, and then each
    warning the runs gave, once); first the ``--set`` items every run had (``sets``:
    :attr:`Trial.sets`), if any."""
    given = ", ".join(f"`{k}={_text(v)}`" for k, v in sets)
    lines = [f"Every run with --set {given}.", ""] if sets else []
    for scenario in dict.fromkeys(r["scenario"] for r in rows):
        sub = [r for r in rows if r["scenario"] == scenario]
        columns = COLUMNS + (SUMO_COLUMNS if scenario.endswith(SUMOCFG) else ())
        lines += [
            f"### {scenario}",
            "",
            "| policy | seeds | diverged | " + " | ".join(c for c, _, _ in columns) + " |",
            "|---|---:|---:|" + "---:|" * len(columns),
        ]
        for policy in dict.fromkeys(r["policy"] for r in sub):
            rs = [r for r in sub if r["policy"] == policy]
            cells = []
            for _, key, f in columns:
                m, sd, k = mean_sd(r.get(key) for r in rs)
                cell = "n/a" if k == 0 else f"{f.format(m)} ± {f.format(sd)}"
                if 0 < k < len(rs):
                    cell += f" ({k}/{len(rs)})"
                cells.append(cell)
            diverged = sum(r["status"] == "diverged" for r in rs)
            lines.append(f"| {policy} | {len(rs)} | {diverged} | " + " | ".join(cells) + " |")
        lines.append("")
        # a crashed or timed-out run has no metrics: say which, and why, under its table
        broken = [r for r in sub if r["status"] not in ("completed", "diverged")]
        notes = [
            f"- {r['policy']} seed {r['seed']}: {r['status']} — {r['message']}" for r in broken
        ]
        # what the runs warned of (a SUMO scenario's load-time checks), each once
        notes += [f"- warned: {w}" for w in warnings_once(r.get("warnings") for r in sub)]
        lines += [*notes, ""] if notes else []
    return "\n".join(lines)


def _text(value) -> str:
    """A ``--set`` value as it would be written (``on``/``off`` for a switch)."""
    if isinstance(value, bool):
        return "on" if value else "off"
    return f"{value:g}" if isinstance(value, float) else str(value)


def figure(rows: list[dict], path: Path) -> None:
    """Collision events per 1000 car-steps against the trip-time ratio, per scenario;
    every seed a dot, the mean a marker with sd bars."""
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    cols = min(3, len(scenarios))
    nrows = math.ceil(len(scenarios) / cols)
    fig, axes = plt.subplots(
        nrows, cols, figsize=(5 * cols, 4.2 * nrows), squeeze=False, layout="constrained"
    )
    for ax, scenario in zip(axes.flat, scenarios, strict=False):
        for c, policy in enumerate(policies):
            rs = [r for r in rows if r["scenario"] == scenario and r["policy"] == policy]
            x = np.array([r.get("trip_time_ratio", math.nan) for r in rs], float)
            y = np.array([r.get("collision_events_per_1000", math.nan) for r in rs], float)
            ax.scatter(x, y, s=10, alpha=0.4, color=f"C{c}")
            mx, sx, kx = mean_sd(x)
            my, sy, ky = mean_sd(y)
            if kx and ky:
                ax.errorbar(
                    mx, my, xerr=sx, yerr=sy, fmt="o", color=f"C{c}", capsize=3, label=policy
                )
            else:
                ax.plot([], [], "o", color=f"C{c}", label=f"{policy} (no trip completed)")
        ax.set_title(scenario)
        ax.set_xlabel("trip time / free-flow time")
        ax.set_ylabel("collision events / 1000 car-steps")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(scenarios) :]:
        ax.axis("off")
    fig.savefig(path, dpi=90)
    plt.close(fig)


def compare(trials: list[Trial], out: Path, **where) -> list[dict]:
    """Run the trials on the sweep engine into ``out`` (the trials finished there by an
    earlier run are reused), then write ``table.md`` and ``compare.png`` beside the
    engine's ``results.parquet`` (each written whole or not at all); return the rows.

    Args:
        trials: from :func:`expand`.
        out: the comparison folder: one run folder per trial and the three outputs.
        where: the sweep engine's ``address``, ``cpus``, ``timeout_s`` and ``quiet``
            (:func:`bridge.experiments.sweep.engine`).
    """
    frame = run_trials([engine_trial(t) for t in trials], out, **where)
    rows = frame.to_dict("records")
    atomic_write_bytes(out / "table.md", table(rows, trials[0].sets if trials else ()).encode())
    tmp = out / "compare.tmp.png"
    figure(rows, tmp)
    tmp.replace(out / "compare.png")
    return rows


def compare_command(o: CompareOptions) -> int:
    """``bridge compare``: the grid on the sweep engine, its table printed (unless
    ``--quiet``); exit 1 if a trial failed (a timeout is a result)."""
    trials = expand(list(o.policies), list(o.scenarios), list(range(o.seeds)), o.steps, o.sets)
    stamp = default_out()
    out = Path(o.out) if o.out else stamp.with_name("compare-" + stamp.name)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} exists and is not a folder")
    check_libraries(list(o.policies))  # before the first run, not after an hour
    e = o.engine
    try:
        rows = compare(
            trials, out, address=e.address, cpus=e.cpus, timeout_s=e.timeout, quiet=o.quiet
        )
    except KeyboardInterrupt:
        print(interrupted("compare", out), file=sys.stderr)
        return EXIT_INTERRUPTED
    counts = status_counts(r["status"] for r in rows)
    if not o.quiet:
        print((out / "table.md").read_text())
        print(counts_line(counts, out))
    return EXIT_FAILED if counts["failed"] else 0
