"""``python -m bridge compare``: policies x scenarios x seeds on paired worlds, one table.

Two pieces, so that a sweep engine can run the grid: :func:`expand` turns the grid into
:class:`Trial` configurations, and :func:`run_trial` runs one of them in-process and
returns its summary dict. :func:`compare` runs the trials serially and writes
``results.parquet`` (one row per trial), ``table.md`` (mean +- sd over seeds per scenario
x policy) and ``compare.png``.

Scenarios (model units, the paper's car and arrival radius):

- ``polygon``: the paper's world (N = 50, square of side 5000, random spawn and redrawn
  destinations from the seed), 3000 steps.
- ``head-on``, ``three-way``, ``alone``: the encounter presets of Fig. 1, each car leaving at
  its first destination, for twice the free-flow time of the longest trip.
- ``circle-12``, ``circle-24``, ``cross-2x5``: :mod:`bridge.benchmarks`.

A policy entry is a policy (:data:`bridge.policy.POLICIES`) or a learned-model variant
(:data:`bridge.variants.VARIANTS`, e.g. ``stabilised``). Seed s gives the same spawns and
destinations under every policy (the world stream does not depend on the policy).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bridge.config import ConfigError, ModelConfig, PolicyConfig, RunConfig, WorldConfig
from bridge.layout import Layout

DEFAULT_POLICIES = "learned,stabilised,orca,social-force,collision-free-speed,straight"
DEFAULT_SCENARIOS = "polygon,head-on,three-way,circle-12,circle-24"
LEAVING_PRESETS = ("alone", "head-on", "three-way")
POLYGON_STEPS = 3000

#: (column, summary key, format) of table.md, in order
COLUMNS = (
    ("collision events / 1000 car-steps", "collision_events_per_1000", "{:.3f}"),
    ("overlap pair-steps / 1000", "overlap_pair_steps_per_1000", "{:.1f}"),
    ("min distance", "min_centre_distance", "{:.0f}"),
    ("near-miss pair-steps / 1000", "near_miss_pair_steps_per_1000", "{:.1f}"),
    ("arrivals", "arrivals", "{:.1f}"),
    ("trip-time ratio", "trip_time_ratio", "{:.2f}"),
    ("path-length ratio", "path_length_ratio", "{:.2f}"),
    ("deadlocked bodies (ever)", "deadlocked_bodies", "{:.1f}"),
    ("deadlocked at end", "deadlocked_at_end", "{:.1f}"),
    ("all-arrived ratio", "all_arrived_ratio", "{:.2f}"),
)


@dataclass(frozen=True)
class Trial:
    """One run of the grid.

    Attributes:
        policy: the entry as listed (a policy name or a variant name).
        scenario: a scenario name (module docstring).
        seed: the run's seed.
        steps: total steps, or None for the scenario's own length.
    """

    policy: str
    scenario: str
    seed: int
    steps: int | None = None

    def setup(self) -> tuple[RunConfig, Layout | None]:
        """The run's configuration and layout (None: the random spawn)."""
        model, policy = resolve_entry(self.policy)
        if self.scenario == "polygon":
            cfg = RunConfig(model, WorldConfig(), steps=self.steps or POLYGON_STEPS,
                            seed=self.seed, policy=policy)  # fmt: skip
            return cfg, None
        from bridge.presets import get_preset

        p = get_preset(self.scenario)
        layout, _ = p.place(model, self.seed)
        steps = p.steps
        if self.scenario in LEAVING_PRESETS:
            layout = dataclasses.replace(layout, on_arrival="leave")
            from bridge.benchmarks import _steps

            steps = _steps(float(np.max(np.hypot(*(layout.dest - layout.r).T))))
        cfg = dataclasses.replace(p.config(model, steps=self.steps or steps, seed=self.seed),
                                  policy=policy)  # fmt: skip
        return cfg, layout


def resolve_entry(entry: str) -> tuple[ModelConfig, PolicyConfig]:
    """A ``--policies`` entry: a variant (learned with its options) or a policy."""
    from bridge.policy import POLICIES
    from bridge.variants import VARIANTS

    if entry in VARIANTS:
        return VARIANTS[entry].apply(ModelConfig()), PolicyConfig("learned")
    if entry in POLICIES:
        return ModelConfig(), PolicyConfig(entry)
    raise ConfigError(f"unknown policy {entry!r} (valid: {', '.join([*POLICIES, *VARIANTS])})")


def scenario_names() -> list[str]:
    from bridge.benchmarks import BENCHMARKS

    return ["polygon", *LEAVING_PRESETS, *BENCHMARKS]


def expand(policies: list[str], scenarios: list[str], seeds: list[int],
           steps: int | None = None) -> list[Trial]:  # fmt: skip
    """The grid as trials (scenario-major, then policy, then seed), every entry checked."""
    for p in policies:
        resolve_entry(p)
    known = scenario_names()
    for s in scenarios:
        if s not in known:
            raise ConfigError(f"unknown scenario {s!r} (valid: {', '.join(known)})")
    return [Trial(p, s, seed, steps) for s in scenarios for p in policies for seed in seeds]


def run_trial(trial: Trial) -> dict:
    """Run one trial in-process (no outputs written): its summary dict (the grid keys,
    status, steps done, wall time and every metric of ``Coupling.summary``)."""
    from bridge.coupling import ModelDiverged, kinematic_world

    config, layout = trial.setup()
    coupling = kinematic_world(config, initial=layout, evaluate=True)
    status, message = "completed", ""
    t0 = time.perf_counter()
    try:
        coupling.run(config.steps - coupling.step_index)
    except ModelDiverged as e:
        status, message = "diverged", str(e)
    finally:
        wall = time.perf_counter() - t0
        coupling.close()
    return {"policy": trial.policy, "scenario": trial.scenario, "seed": trial.seed,
            "status": status, "message": message, "steps_done": coupling.step_index,
            "wall_time_s": wall, **coupling.summary()}  # fmt: skip


def mean_sd(values) -> tuple[float, float, int]:
    """Mean and sample sd over the finite values, and how many were finite."""
    x = np.array([v for v in values if v is not None and math.isfinite(float(v))], float)
    if not len(x):
        return math.nan, math.nan, 0
    return float(x.mean()), float(x.std(ddof=1)) if len(x) > 1 else 0.0, len(x)


def table(rows: list[dict]) -> str:
    """``table.md``: per scenario, one line per policy, mean +- sd over seeds (n/k where
    only k of n seeds have a value, e.g. no trip completed or the run diverged)."""
    lines = []
    for scenario in dict.fromkeys(r["scenario"] for r in rows):
        sub = [r for r in rows if r["scenario"] == scenario]
        lines += [f"### {scenario}", "",
                  "| policy | seeds | diverged | " + " | ".join(c for c, _, _ in COLUMNS) + " |",
                  "|---|---:|---:|" + "---:|" * len(COLUMNS)]  # fmt: skip
        for policy in dict.fromkeys(r["policy"] for r in sub):
            rs = [r for r in sub if r["policy"] == policy]
            cells = []
            for _, key, f in COLUMNS:
                m, sd, k = mean_sd(r.get(key) for r in rs)
                cell = "n/a" if k == 0 else f"{f.format(m)} ± {f.format(sd)}"
                if 0 < k < len(rs):
                    cell += f" ({k}/{len(rs)})"
                cells.append(cell)
            diverged = sum(r["status"] == "diverged" for r in rs)
            lines.append(f"| {policy} | {len(rs)} | {diverged} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def figure(rows: list[dict], path: Path) -> None:
    """Collision events per 1000 car-steps against the trip-time ratio, per scenario;
    every seed a dot, the mean a marker with sd bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    cols = min(3, len(scenarios))
    nrows = math.ceil(len(scenarios) / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(5 * cols, 4.2 * nrows), squeeze=False,
                             layout="constrained")  # fmt: skip
    for ax, scenario in zip(axes.flat, scenarios, strict=False):
        for c, policy in enumerate(policies):
            rs = [r for r in rows if r["scenario"] == scenario and r["policy"] == policy]
            x = np.array([r["trip_time_ratio"] for r in rs], float)
            y = np.array([r["collision_events_per_1000"] for r in rs], float)
            ax.scatter(x, y, s=10, alpha=0.4, color=f"C{c}")
            mx, sx, kx = mean_sd(x)
            my, sy, ky = mean_sd(y)
            if kx and ky:
                ax.errorbar(mx, my, xerr=sx, yerr=sy, fmt="o", color=f"C{c}", capsize=3,
                            label=policy)  # fmt: skip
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


def compare(trials: list[Trial], out: Path, progress=None) -> list[dict]:
    """Run every trial serially, write ``results.parquet``, ``table.md``, ``compare.png``
    into ``out`` (each written whole or not at all); return the rows."""
    import pandas as pd

    from bridge.recording import atomic_write_bytes

    rows = []
    for k, t in enumerate(trials):
        rows.append(run_trial(t))
        if progress is not None:
            progress(k + 1, len(trials), rows[-1])
    out.mkdir(parents=True, exist_ok=True)
    frame = pd.DataFrame(rows)
    tmp = out / "results.parquet.tmp"
    frame.to_parquet(tmp, index=False)
    tmp.replace(out / "results.parquet")
    atomic_write_bytes(out / "table.md", table(rows).encode())
    tmp = out / "compare.tmp.png"
    figure(rows, tmp)
    tmp.replace(out / "compare.png")
    return rows
