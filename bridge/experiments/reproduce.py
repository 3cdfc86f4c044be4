"""``bridge reproduce``: the paper's setting over seeds and the sensitivity sweep.

A front end on the sweep engine (:func:`bridge.experiments.sweep.run_trials`, on Ray): every
run is a ``bridge kinematic --quiet --trace-every 10`` trial (one per seed and setting,
``--jobs`` CPUs; the settings: :mod:`bridge.experiments.catalogue`), so a run that
diverges has ``summary.json`` status ``diverged`` and is counted as such; it is never
dropped. Finished runs are reused when the command is repeated with the same ``--out``
(a sweep can be continued).

Outputs in ``--out``: ``table.md`` (mean +- sd over the seeds that did not diverge),
``runs.csv`` (one row per run), ``fig2-seeds.png`` (Fig. 2 averaged over seeds with a
+-1 sd band, the paper's model beside the stabilised variant) and one folder per run.
"""

from __future__ import annotations

import shlex
import sys
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pandas as pd

from bridge.analysis.figures import loss_band_figure
from bridge.analysis.runs import checkpoint_mean_loss, last_checkpoint
from bridge.core.errors import ConfigError
from bridge.experiments import docs
from bridge.experiments.catalogue import BAND_SETTINGS, ONE_AT_A_TIME, full_grid
from bridge.experiments.flags import EXIT_FAILED
from bridge.experiments.options import ReproduceOptions
from bridge.experiments.provenance import git_commit
from bridge.experiments.report import mean_sd
from bridge.experiments.spec import Trial, keys_to_flags, kinematic_keys, resolve_kinematic
from bridge.experiments.sweep import run_trials

TRACE_EVERY = 10


def plan(seeds: int, steps: int, n: int, variants: dict[str, dict]) -> list[Trial]:
    """One sweep trial per variant and seed: ``<variant>/seed-<k>`` (``/`` in a variant's
    name becomes ``_``), ``bridge kinematic`` with the variant's keys, trace every 10.

    Args:
        variants: name -> ``bridge kinematic`` keys (:data:`ONE_AT_A_TIME`, :func:`full_grid`).
    """
    trials = []
    for name, settings in variants.items():
        for seed in range(seeds):
            keys = {
                **settings,
                "seed": seed,
                "steps": steps,
                "n": n,
                "trace_every": TRACE_EVERY,
            }
            where = f"variant {name}"
            trials.append(
                Trial(
                    f"{name.replace('/', '_')}/seed-{seed}",
                    keys,
                    resolved=resolve_kinematic(keys, where),
                    labels={"variant": name},
                )
            )
    return trials


def _loss(directory: Path) -> np.ndarray:
    ckpt = last_checkpoint(directory)
    return checkpoint_mean_loss(ckpt)[:, 0] if ckpt is not None else np.zeros(0)


METRICS = (
    "tau",
    "loss_plateau",
    "arrivals",
    "share_arrived",
    "collision_events_per_1000",
    "overlap_pair_steps_per_1000",
    "min_centre_distance",
    "mean_trip_time",
)


COLUMNS = (
    ("τ [steps]", "tau", "{:.0f}"),
    ("plateau H̄", "loss_plateau", "{:.3f}"),
    ("arrivals", "arrivals", "{:.0f}"),
    ("share arrived", "share_arrived", "{:.2f}"),
    ("collision events / 1000 car-steps", "collision_events_per_1000", "{:.2f}"),
)


def markdown_table(rows: pd.DataFrame, order) -> str:
    """One line per variant: mean +- sd over its seeds that did not diverge."""
    head = ["variant", "seeds"] + [c[0] for c in COLUMNS] + ["diverged"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    notes = []
    for variant in order:
        r = rows[rows["variant"] == variant]
        if r.empty:
            continue
        ok = r[r["status"] == "completed"]
        div = r[r["status"] == "diverged"]
        failed = r[r["status"] == "failed"]
        cells = [f"`{variant}`", str(len(r))] + [mean_sd(ok[k], f) for _, k, f in COLUMNS]
        cells.append(f"{len(div)}/{len(r)}")
        lines.append("| " + " | ".join(cells) + " |")
        for _, d in div.iterrows():
            notes.append(f"- `{variant}` seed {d['seed']}: diverged — {d['message']}")
        for _, d in failed.iterrows():
            notes.append(f"- `{variant}` seed {d['seed']}: FAILED — {d['message']}")
        for _, d in r[r["status"] == "timeout"].iterrows():
            notes.append(f"- `{variant}` seed {d['seed']}: TIMEOUT — {d['message']}")
    out = "\n".join(lines)
    if notes:
        out += "\n\n" + "\n".join(notes)
    return out


def reproduce(
    seeds: int,
    steps: int,
    n: int,
    variants: dict[str, dict],
    out: Path,
    jobs: int | None,
    quiet: bool = False,
    command: str = "",
    address: str | None = None,
) -> pd.DataFrame:
    """Run the sweep on Ray (:func:`bridge.experiments.sweep.run_trials`, ``jobs`` CPUs), write
    ``table.md``, ``runs.csv``, ``fig2-seeds.png`` (and the engine's ``results.parquet``).

    Args:
        variants: name -> ``bridge kinematic`` keys.

    Returns:
        one row per run (variant, seed, status, message, metrics of its summary).
    """
    df = run_trials(plan(seeds, steps, n, variants), out, address=address, cpus=jobs, quiet=quiet)
    keep = ["variant", "seed", "status", "message", "dir", "steps_done", *METRICS]
    df = df[[c for c in keep if c in df.columns]]
    df.to_csv(out / "runs.csv", index=False)
    shown = [v for v in variants if v in BAND_SETTINGS] or list(variants)[:2]
    band = {
        v: [
            _loss(Path(r["dir"]))
            for _, r in df[df["variant"] == v].iterrows()
            if r["status"] != "failed"
        ]
        for v in shown
    }
    loss_band_figure(
        band,
        out / "fig2-seeds.png",
        title=f"Fig. 2 over seeds 0-{seeds - 1} (N = {n}, {steps} steps)",
    )
    (out / "table.md").write_text(report_text(df, seeds, steps, n, variants, command))
    return df


def report_text(
    df: pd.DataFrame, seeds: int, steps: int, n: int, variants: dict[str, dict], command: str
) -> str:
    """``table.md``: provenance, the table, each variant's flags, the figure."""
    stamp = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    actions = kinematic_keys()
    flags = {k: " ".join(keys_to_flags(v, actions)) for k, v in variants.items()}
    return (
        f"# Reproducing the paper\n\n"
        f"Generated by `{command}` at commit {git_commit(Path(__file__).parent)}, {stamp}.\n"
        f"N = {n}, {steps} steps, seeds 0–{seeds - 1}; mean ± sd over the seeds that did not "
        f"diverge; τ from the exponential fit of H̄ over the first 1000 steps; plateau: mean "
        f"H̄ from step 1000 to the end.\n\n"
        + markdown_table(df, list(variants))
        + "\n\nVariants: "
        + "; ".join(
            f"`{k}` = `{v or '(the paper: elman, λ = 1e6, order 1)'}`" for k, v in flags.items()
        )
        + ".\n\n![Fig. 2 over seeds](fig2-seeds.png)\n"
    )


def reproduce_command(o: ReproduceOptions) -> int:
    """``bridge reproduce``: the settings over seeds into ``--out``, the table printed; exit
    1 if a run failed (a diverged run is a result). With ``--docs``: the READMEs' generated
    tables instead (:mod:`bridge.experiments.docs`)."""
    if o.docs:
        names = list(o.only) if o.only else list(docs.BLOCKS)
        docs.regenerate(names, Path(o.out or "runs/docs").resolve())
        return 0
    if o.only:
        raise ConfigError("--only goes with --docs")
    variants = full_grid() if o.full_grid else dict(ONE_AT_A_TIME)
    if o.variants:
        unknown = [v for v in o.variants if v not in variants]
        if unknown:
            raise ConfigError(
                f"unknown variant(s) {', '.join(unknown)} (known: {', '.join(variants)})"
            )
        variants = {v: variants[v] for v in o.variants}
    stamp = datetime.now().strftime("reproduce-%Y%m%d-%H%M%S")
    out = Path(o.out) if o.out else Path("runs") / stamp
    command = "python -m bridge reproduce " + shlex.join(sys.argv[2:] if len(sys.argv) > 2 else [])
    df = reproduce(
        o.seeds, o.steps, o.n, variants, out, o.jobs, o.quiet, command.strip(), address=o.address
    )
    print((out / "table.md").read_text())
    print(f"outputs in {out}")
    return EXIT_FAILED if (df["status"] == "failed").any() else 0
