"""``bridge reproduce``: the paper's setting over seeds and the sensitivity sweep; and the
``bridge analyse`` command.

A front end on the sweep engine (``bridge.experiments.sweep.run_trials``, on Ray): every run is a
``bridge kinematic --quiet --trace-every 10`` trial (one per seed and variant, ``--jobs``
CPUs), so a run that diverges has ``summary.json`` status ``diverged`` and is counted as
such; it is never dropped. Finished runs are reused when the command is repeated with
the same ``--out`` (a sweep can be continued).

Outputs in ``--out``: ``table.md`` (mean +- sd over the seeds that did not diverge),
``runs.csv`` (one row per run), ``fig2-seeds.png`` (Fig. 2 averaged over seeds with a
+-1 sd band, the paper's model beside the stabilised variant) and one folder per run.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import subprocess
import sys
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from bridge.core.errors import ConfigError
from bridge.experiments.sweep import mean_sd

if TYPE_CHECKING:  # (the CLI imports this module for its flags: pandas is not needed there)
    import pandas as pd

# One-at-a-time sweep around the paper's setting (elman, lambda 1e6, order 1).
VARIANTS: dict[str, list[str]] = {
    "paper": [],
    "sync": ["--recurrence", "sync"],
    "settle-2": ["--recurrence", "settle-2"],
    "lambda-1e7": ["--lambda1", "1e7", "--lambda2", "1e7"],
    "order-0": ["--order", "0"],
    "stabilised": [
        "--inputs",
        "log1p",
        "--grad-clip",
        "1",
        "--lambda1",
        "3e7",
        "--lambda2",
        "3e7",
    ],
}
BAND_VARIANTS = ("paper", "stabilised")
TRACE_EVERY = 10


def full_grid() -> dict[str, list[str]]:
    """recurrence x lambda x order (12 variants) plus the stabilised one.

    The paper's own cell (elman, lambda 1e6, order 1) is named ``paper``, so that the
    seed-averaged figure shows it beside the stabilised variant.
    """
    out = {}
    for rec in ("elman", "sync", "settle-2"):
        for lam in ("1e6", "1e7"):
            for order in ("1", "0"):
                name = f"{rec}/lambda-{lam}/order-{order}"
                if name == "elman/lambda-1e6/order-1":
                    name = "paper"
                out[name] = [
                    "--recurrence",
                    rec,
                    "--lambda1",
                    lam,
                    "--lambda2",
                    lam,
                    "--order",
                    order,
                ]
    out["stabilised"] = VARIANTS["stabilised"]
    return out


def add_reproduce_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seeds", type=int, default=5, help="seeds 0..K-1 per variant")
    p.add_argument("--steps", type=int, default=10000, help="steps per run")
    p.add_argument("--n", type=int, default=50, help="particles per run")
    p.add_argument(
        "--variants",
        default=None,
        help=f"comma-separated subset (default all: {','.join(VARIANTS)})",
    )
    p.add_argument(
        "--full-grid",
        action="store_true",
        help="recurrence x lambda x order (12) + stabilised instead of one at a time",
    )
    p.add_argument(
        "--jobs",
        type=int,
        default=os.cpu_count() or 1,
        help="CPUs of the local Ray (parallel runs), or the most used on a cluster",
    )
    p.add_argument(
        "--address",
        default=None,
        help="join a Ray cluster (auto, ray://host:10001); default: a local Ray",
    )
    p.add_argument("--out", default=None, help="output folder (default: runs/reproduce-<time>)")
    p.add_argument("--quiet", action="store_true", help="no line per finished run")


def plan(seeds: int, steps: int, n: int, variants: dict[str, list[str]]) -> list:
    """One sweep trial per variant and seed: ``<variant>/seed-<k>`` (``/`` in a variant's
    name becomes ``_``), ``bridge kinematic`` with the variant's flags, trace every 10."""
    from bridge.experiments.spec import Trial, flags_to_keys, resolve_kinematic

    trials = []
    for name, flags in variants.items():
        for seed in range(seeds):
            keys = {
                **flags_to_keys(flags),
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
    from bridge.analysis.runs import checkpoint_mean_loss, last_checkpoint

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


def git_commit(cwd: Path) -> str:
    try:
        git = {"cwd": cwd, "capture_output": True, "text": True}
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], check=True, **git)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], **git)
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head.stdout.strip() + (" (with uncommitted changes)" if dirty.stdout.strip() else "")


def reproduce(
    seeds: int,
    steps: int,
    n: int,
    variants: dict[str, list[str]],
    out: Path,
    jobs: int | None,
    quiet: bool = False,
    command: str = "",
    address: str | None = None,
) -> pd.DataFrame:
    """Run the sweep on Ray (:func:`bridge.experiments.sweep.run_trials`, ``jobs`` CPUs), write
    ``table.md``, ``runs.csv``, ``fig2-seeds.png`` (and the engine's ``results.parquet``).

    Returns:
        one row per run (variant, seed, status, message, metrics of its summary).
    """
    from bridge.analysis.figures import loss_band_figure
    from bridge.experiments.sweep import run_trials

    df = run_trials(plan(seeds, steps, n, variants), out, address=address, cpus=jobs, quiet=quiet)
    keep = ["variant", "seed", "status", "message", "dir", "steps_done", *METRICS]
    df = df[[c for c in keep if c in df.columns]]
    df.to_csv(out / "runs.csv", index=False)
    band = {
        v: [
            _loss(Path(r["dir"]))
            for _, r in df[df["variant"] == v].iterrows()
            if r["status"] != "failed"
        ]
        for v in variants
        if v in BAND_VARIANTS
    }
    if not band:
        band = {
            v: [
                _loss(Path(r["dir"]))
                for _, r in df[df["variant"] == v].iterrows()
                if r["status"] != "failed"
            ]
            for v in list(variants)[:2]
        }
    loss_band_figure(
        band,
        out / "fig2-seeds.png",
        title=f"Fig. 2 over seeds 0-{seeds - 1} (N = {n}, {steps} steps)",
    )
    stamp = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    text = (
        f"# Reproducing the paper\n\n"
        f"Generated by `{command}` at commit {git_commit(Path(__file__).parent)}, {stamp}.\n"
        f"N = {n}, {steps} steps, seeds 0–{seeds - 1}; mean ± sd over the seeds that did not "
        f"diverge; τ from the exponential fit of H̄ over the first 1000 steps; plateau: mean "
        f"H̄ from step 1000 to the end.\n\n"
        + markdown_table(df, list(variants))
        + "\n\nVariants: "
        + "; ".join(
            f"`{k}` = `{' '.join(v) or '(the paper: elman, λ = 1e6, order 1)'}`"
            for k, v in variants.items()
        )
        + ".\n\n![Fig. 2 over seeds](fig2-seeds.png)\n"
    )
    (out / "table.md").write_text(text)
    return df


def reproduce_command(a: argparse.Namespace) -> int:
    if a.seeds < 1 or a.steps < 1 or a.n < 1 or a.jobs < 1:
        raise ConfigError("--seeds, --steps, --n and --jobs must be positive")
    variants = full_grid() if a.full_grid else dict(VARIANTS)
    if a.variants:
        names = [v.strip() for v in a.variants.split(",") if v.strip()]
        unknown = [v for v in names if v not in variants]
        if unknown:
            raise ConfigError(
                f"unknown variant(s) {', '.join(unknown)} (known: {', '.join(variants)})"
            )
        variants = {v: variants[v] for v in names}
    stamp = datetime.now().strftime("reproduce-%Y%m%d-%H%M%S")
    out = Path(a.out) if a.out else Path("runs") / stamp
    command = "python -m bridge reproduce " + shlex.join(sys.argv[2:] if len(sys.argv) > 2 else [])
    df = reproduce(
        a.seeds, a.steps, a.n, variants, out, a.jobs, a.quiet, command.strip(), address=a.address
    )
    print((out / "table.md").read_text())
    print(f"outputs in {out}")
    return 1 if (df["status"] == "failed").any() else 0


# -- bridge analyse --------------------------------------------------------------------


def analyse_command(a: argparse.Namespace) -> int:
    """Metrics table and figures of a run folder or an FCD file."""
    from bridge.analysis import figures as F
    from bridge.analysis import runs as A
    from bridge.analysis.encounters import passing_sides

    path = Path(a.path)
    known = None  # SUMO FCD: (type -> length, type -> width) in m
    if path.is_dir():
        run = A.read_run(path)
        states, trace, loss = run.states(), run.trace, run.mean_loss
        out = Path(a.out) if a.out else path / "analysis"
        unit, time_unit, label = "model units", "steps", str(path)
    elif path.is_file():
        from bridge.analysis import fcd as F_

        raw = A.read_fcd(path, net=a.net)
        vtypes = [Path(f) for f in (a.vtypes or "").split(",") if f]
        if a.car_length is None and a.car_width is None:
            # SUMO's own FCD: each type's size from the vTypes (built-in types included),
            # in its own units (m)
            table = F_.type_sizes(vtypes)
            unknown = sorted(set(raw["type"]) - set(table))
            if not unknown and len(raw):
                known = (
                    {t: table[t][0] for t in set(raw["type"])},
                    {t: table[t][1] for t in set(raw["type"])},
                )
            elif vtypes:
                raise ConfigError(
                    f"FCD {path}: no vType for type(s) {', '.join(unknown)} in --vtypes {a.vtypes}"
                )
        if known is not None:
            length, width = known
            unit = "m (SUMO FCD, sizes of the vTypes)"
        else:
            length = a.car_length if a.car_length is not None else A.DEFAULT_LENGTH
            width = a.car_width if a.car_width is not None else A.DEFAULT_WIDTH
            unit = "FCD units"
        fcd = A.fcd_centres(raw, length)
        states, trace, loss = A.states_from_fcd(fcd, length, width), None, None
        out = Path(a.out) if a.out else path.parent / f"{path.name.split('.')[0]}-analysis"
        time_unit, label = "FCD time", str(path)
    else:
        raise ConfigError(f"no run folder or FCD file {path}")
    if states.empty:
        raise ConfigError(f"{path} holds no vehicle positions")
    an = A.analyse(states, trace)
    m = dict(an.metrics)
    if not path.is_dir() and known is not None:
        # SUMO FCD: bodies and collision events by kind (persons by their type)
        persons = F_.person_types(vtypes)
        kind = raw.drop_duplicates("id").set_index("id")["type"].isin(persons)
        m["fcd_vehicles"], m["fcd_persons"] = int((~kind).sum()), int(kind.sum())
        col = an.collisions
        n_person = col["a"].map(kind).astype(int) + col["b"].map(kind).astype(int)
        for k, name in enumerate(("vehicle_vehicle", "vehicle_person", "person_person")):
            m[f"{name}_collision_events"] = int((n_person == k).sum())
    if path.is_dir() and run.summary.get("backend") == "sumo":
        # learner-SUMO contacts by kind, as the run counted them every step (the FCD
        # analysis above pairs the learners among themselves)
        sm = run.summary.get("metrics", {})
        for key in ("vehicle_collision_events", "person_collision_events"):
            if key in sm:
                m[key] = sm[key]
        for kind, n in (run.summary.get("sensed") or {}).items():
            m[f"sensed_{kind}"] = n
    if loss is not None and len(loss):
        from bridge.model.metrics import TAU_WINDOW, fit_decay

        fit = fit_decay(loss[:, 0])
        m["tau"] = fit.tau if fit.ok else math.nan
        m["tau_r2"] = fit.r2
        m["tau_fit"] = "ok" if fit.ok else f"no fit: {fit.reason}"
        plateau = loss[TAU_WINDOW:, 0]
        m["loss_plateau"] = float(plateau.mean()) if len(plateau) else math.nan
    out.mkdir(parents=True, exist_ok=True)
    written = []
    if loss is not None and len(loss) >= 10:
        written.append(F.loss_figure(loss, out / "loss.png", title=f"Mean loss of {label}"))
    enc = an.encounters
    pick = enc[enc["complete"]].sort_values("min_distance")
    if pick.empty:
        pick = enc.sort_values("min_distance")
    written.append(
        F.encounter_figure(
            states,
            pick,
            out / "encounters.png",
            count=a.encounters,
            unit=unit,
            title=f"Closest encounters of {label}",
        )
    )
    if states["id"].nunique() <= 5:
        title = f"All trajectories of {label}"
        if len(pick):
            title += f"\n(boxes at the closest approach, t = {pick['t_closest'].iloc[0]:g})"
        mark = pick["t_closest"].iloc[0] if len(pick) else None
        written.append(
            F.scenario_figure(states, out / "trajectories.png", title, unit=unit, mark=mark)
        )
    close = enc[enc["min_distance"] < float(states["length"].max())]
    written.append(
        F.sides_figure(
            passing_sides(close),
            out / "sides.png",
            time_unit=time_unit,
            t_range=states["time"].agg(["min", "max"]),
            title=f"Passing sides of close encounters, {label}",
        )
    )
    if a.animate:
        written.append(
            F.animate(
                states, out / "animation.gif", stride=a.stride, unit=unit, time_unit=time_unit
            )
        )
    enc.to_csv(out / "encounters.csv", index=False)
    an.collisions.to_csv(out / "collisions.csv", index=False)
    from bridge.sim.recording import write_json

    preset = run.summary.get("preset") if path.is_dir() else None
    if preset:
        from bridge.sim.presets import outcome

        m["preset_outcome"] = outcome(preset["name"], states)
    write_json(out / "metrics.json", m)
    print(f"metrics of {label}")
    print(A.metrics_table(m))
    if preset:
        print(f"preset outcome: {json.dumps(m['preset_outcome'])}")
    for p in written:
        print(f"wrote {p}")
    return 0
