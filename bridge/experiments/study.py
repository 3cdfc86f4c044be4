"""The safety study: is there a learned variant that drives as safely as ORCA?

Two pieces of the study that are code, so they are tested and rerunnable:

- :func:`select`: the selection rule that ``scenarios/sweeps/study-safe.toml`` fixes in
  advance, applied to that search's ``results.parquet`` (the ``safe`` variant is its pick);
- :func:`pareto_figure`: collisions against arrivals, every search point and every policy
  or variant of an evaluation (``bridge compare``'s ``results.parquet``) in one plot.

The search and the evaluation themselves are ``bridge sweep`` and ``bridge compare`` runs
(the commands are in ``scenarios/README.md``, section Study).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from bridge.analysis import figures
from bridge.analysis.figures import COLOURS, plt
from bridge.analysis.runs import read_run
from bridge.core.variants import get_variant
from bridge.experiments.search import pareto_front
from bridge.model.metrics import fit_decay

#: the search space of scenarios/sweeps/study-safe.toml, in its order
SPACE = ("speed_floor", "extent", "lambda1", "lambda2", "eta", "inputs", "grad_clip", "grad_steps")
#: the summary metrics the rule reads: (events, overlap pair-steps, events per 1000)
AFTER_SPAWN = (
    "collision_events_after_spawn",
    "overlap_pair_steps_after_spawn",
    "collision_events_after_spawn_per_1000",
)
#: stage 1's rule as written (spawn overlaps included: seeds 101, 102 can never be clean)
ALL_EVENTS = ("collision_events", "overlap_pair_steps", "collision_events_per_1000")


def points_table(results: pd.DataFrame, counts=AFTER_SPAWN) -> pd.DataFrame:
    """Per search point: ``trials``, ``completed`` (every trial completed: none diverged,
    failed or timed out), the worst seed's ``events`` and ``overlaps``, the means
    ``events_per_1000`` and ``arrivals``; indexed by point. ``counts`` names the three
    summary metrics read as events, overlaps and events per 1000."""
    events, overlaps, rate = counts
    g = results.groupby("point", sort=True)
    return pd.DataFrame(
        {
            "trials": g.size(),
            "completed": g["status"].agg(lambda s: bool((s == "completed").all())),
            "events": g[events].max(),
            "overlaps": g[overlaps].max(),
            "events_per_1000": g[rate].mean(),
            "arrivals": g["arrivals"].mean(),
        }
    )


def select(results: pd.DataFrame, space=SPACE, counts=AFTER_SPAWN) -> tuple[int, dict]:
    """The study's pre-registered rule: among the points whose every trial completed with
    zero collision events and zero overlap pair-steps after spawn, the most arrivals (mean
    over its trials); if there is none, the fewest collision events after spawn per 1000
    car-steps, then the most arrivals. Ties go to the earlier point.

    Args:
        results: a search's ``results.parquet`` (one row per trial, a ``point`` column;
            several searches concatenated need distinct point numbers).
        space: the searched keys to return.
        counts: the metrics read (:data:`AFTER_SPAWN`; :data:`ALL_EVENTS`: stage 1's rule
            as first written).

    Returns:
        ``(point, {key: value})``.

    Raises:
        ValueError: no point has every trial completed.
    """
    per = points_table(results, counts)
    ok = per[per["completed"]]
    if ok.empty:
        raise ValueError("no search point has every trial completed")
    clean = ok[(ok["events"] == 0) & (ok["overlaps"] == 0)]
    if len(clean):
        pick = clean.sort_values("arrivals", ascending=False, kind="stable")
    else:
        pick = ok.sort_values(
            ["events_per_1000", "arrivals"], ascending=[True, False], kind="stable"
        )
    point = int(pick.index[0])
    row = results[results["point"] == point].iloc[0]
    return point, {k: row[k].item() if hasattr(row[k], "item") else row[k] for k in space}


def pareto_figure(
    search: pd.DataFrame,
    evaluation: pd.DataFrame | None,
    path,
    scenario: str = "polygon",
    chosen: int | None = None,
    title: str | None = None,
    counts=AFTER_SPAWN,
) -> Path:
    """Collision events after spawn per 1000 car-steps (symlog) against arrivals.

    Args:
        search: the search's ``results.parquet``: each point is a dot at its means (hollow
            where a trial did not complete), its Pareto front (of the completed points:
            fewer events, more arrivals) joined by a line, ``chosen`` starred.
        evaluation: a ``bridge compare`` ``results.parquet`` or None: each policy or
            variant on ``scenario`` is a labelled marker at its mean, with +-1 sd bars.
        path: the PNG to write.
    """
    per = points_table(search, counts)
    rate = counts[2]
    fig, ax = plt.subplots(figsize=(7, 5))
    _draw_search(ax, per, chosen)
    if evaluation is not None:
        _draw_evaluation(ax, evaluation[evaluation["scenario"] == scenario], rate)
    ax.set_xscale("symlog", linthresh=0.01)
    ax.set_xlabel(rate.replace("_", " ").replace(" per 1000", " / 1000 car-steps") + " (symlog)")
    ax.set_ylabel("arrivals")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(title or f"{scenario}: safety against progress")
    fig.tight_layout()
    return figures.save(fig, path)


def _draw_search(ax, per: pd.DataFrame, chosen: int | None) -> None:
    """The search points of :func:`points_table` at their means, their Pareto front and
    the chosen point."""
    done = per[per["completed"]]
    ax.scatter(
        done["events_per_1000"],
        done["arrivals"],
        s=14,
        color="0.55",
        label=f"search points ({len(per)}, means over their seeds)",
    )
    broken = per[~per["completed"]]
    if len(broken):
        ax.scatter(
            broken["events_per_1000"],
            broken["arrivals"],
            s=14,
            facecolors="none",
            edgecolors="0.55",
            label="a seed diverged or failed",
        )
    if len(done):
        ys = done[["events_per_1000", "arrivals"]].to_numpy(float)
        front = done.iloc[pareto_front(ys, ("min", "max"))].sort_values("events_per_1000")
        ax.plot(
            front["events_per_1000"],
            front["arrivals"],
            "-",
            color="0.3",
            lw=1,
            label="Pareto front of the search",
        )
    if chosen is not None and chosen in per.index:
        c = per.loc[chosen]
        ax.scatter(
            [c["events_per_1000"]],
            [c["arrivals"]],
            marker="*",
            s=180,
            color="k",
            zorder=5,
            label=f"chosen point {chosen} (safe)",
        )


def _draw_evaluation(ax, ev: pd.DataFrame, rate: str) -> None:
    """Each policy or variant of an evaluation's scenario at its mean, +-1 sd bars."""
    seeds = sorted(ev["seed"].unique())
    for k, (policy, rs) in enumerate(ev.groupby("policy", sort=False)):
        x = rs[rate].to_numpy(float)
        y = rs["arrivals"].to_numpy(float)
        ax.errorbar(
            np.nanmean(x),
            np.nanmean(y),
            xerr=np.nanstd(x, ddof=1),
            yerr=np.nanstd(y, ddof=1),
            fmt="o",
            capsize=3,
            ms=7,
            color=COLOURS[k % len(COLOURS)],
            label=f"{policy} (seeds {seeds[0]}-{seeds[-1]})",
        )


def load_searches(directories) -> pd.DataFrame:
    """The ``results.parquet`` of several searches as one table, the k-th search's points
    numbered from 1000 k (so stage 2's point 15 is 1015)."""
    frames = []
    for k, d in enumerate(directories):
        r = pd.read_parquet(Path(d) / "results.parquet").copy()
        r["point"] = r["point"] + 1000 * k
        frames.append(r)
    return pd.concat(frames, ignore_index=True)


def report(searches, evaluation, figure) -> tuple[int, dict]:
    """Apply :func:`select` to the searches' trials and draw :func:`pareto_figure` with the
    ``bridge compare`` folder ``evaluation``; returns the pick."""
    results = load_searches(searches)
    point, values = select(results)
    ev = pd.read_parquet(Path(evaluation) / "results.parquet")
    title = "polygon, N = 50, 10^4 steps: every searched setting, every baseline"
    pareto_figure(results, ev, figure, chosen=point, title=title)
    return point, values


def _trials(sweep: Path) -> pd.DataFrame:
    """A finished sweep's trials in the spec's order: ``setting``, ``seed``, ``status``,
    ``dir`` (each trial's run folder)."""
    rows = pd.read_parquet(Path(sweep) / "results.parquet")
    rows["dir"] = [str(Path(sweep) / Path(d).name) for d in rows["dir"]]
    if "setting" not in rows:  # (a comparison's trials: by policy)
        rows["setting"] = rows["policy"]
    return rows


def analysed(run: str) -> Path:
    """``bridge analyse RUN --out RUN/analysis``, as a user types it; the folder."""
    out = Path(run) / "analysis"
    argv = [sys.executable, "-m", "bridge", "analyse", run, "--out", str(out)]
    subprocess.run(argv, check=True, capture_output=True)
    return out


#: the rule table's columns: (heading, metrics.json key of ``bridge analyse``, format)
RULE_COLUMNS = (
    ("frames", "frames", "{:.0f}"),
    ("encounters", "encounters", "{:.0f}"),
    ("close", "close_encounters", "{:.0f}"),
    ("passes", "rule_passes", "{:.0f}"),
    ("cars", "rule_cars", "{:.0f}"),
    ("share left", "rule_share_left", "{:.3f}"),
    ("majority share", "rule_majority_share", "{:.3f}"),
    ("expected", "rule_majority_expected", "{:.3f}"),
    ("X²", "rule_chi2", "{:.1f}"),
    ("df", "rule_df", "{:.0f}"),
    ("p sim", "rule_p_sim", "{:.4f}"),
    ("p chi2", "rule_p_chi2", "{:.4f}"),
    ("p population", "rule_p_population", "{:.3g}"),
    ("left early", "rule_share_left_early", "{:.2f}"),
    ("left late", "rule_share_left_late", "{:.2f}"),
    ("trend z", "rule_trend_z", "{:.2f}"),
    ("p trend", "rule_trend_p", "{:.3g}"),
)


def rule_table(outs, keep: tuple[str, ...] | None = None) -> str:
    """``bridge analyse`` of every trial of the sweep or comparison in ``outs[0]`` (those
    whose setting or policy is in ``keep``), one row each: the rule test's numbers (README,
    *Traffic rule: is there one?*)."""
    lines = ["| run | " + " | ".join(c for c, _, _ in RULE_COLUMNS) + " |"]
    lines.append("|---|" + "---:|" * len(RULE_COLUMNS))
    trials = _trials(outs[0])
    if keep is not None:
        trials = trials[trials["setting"].isin(keep)]
    for t in trials.itertuples():
        m = json.loads((analysed(t.dir) / "metrics.json").read_text())
        cells = ["n/a" if m.get(k) is None else f.format(m[k]) for _, k, f in RULE_COLUMNS]
        lines.append(f"| {t.setting}_seed-{t.seed} ({t.status}) | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def polygon_rule_table(outs) -> str:
    """:func:`rule_table` of the study's evaluation (``bridge compare``) for ``safe`` and
    ``stabilised``, seeds 0–9."""
    return rule_table(outs, keep=("safe", "stabilised"))


#: the τ table's fit windows and the spans of steps whose mean loss it gives
TAU_WINDOWS = (200, 1000, 2000)
LOSS_SPANS = ((50, 100), (500, 1000), (1000, 2000))


def tau_table(outs) -> str:
    """τ over three fit windows and the mean loss over three spans of steps, per trial of
    the τ sweep (``outs[0]``; README, *What sets tau?*)."""
    head = [f"tau (window {w})" for w in TAU_WINDOWS] + [f"H̄ {a}–{b}" for a, b in LOSS_SPANS]
    lines = ["| setting | seed | status | " + " | ".join(head) + " |"]
    lines.append("|---|---|---|" + "---:|" * len(head))
    for t in _trials(outs[0]).itertuples():
        h = read_run(t.dir).mean_loss[:, 0]
        fits = [fit_decay(h, w) for w in TAU_WINDOWS]
        cells = [f"{f.tau:.1f}" if f.ok else f"no fit (R² {f.r2:.2f})" for f in fits]
        cells += [f"{np.nanmean(h[a:b]):.3f}" if len(h) > a else "n/a" for a, b in LOSS_SPANS]
        lines.append(f"| {t.setting} | {t.seed} | {t.status} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def search_summary(outs) -> str:
    """What the two searches (``outs``: stage 1's and stage 2's folders) give under the
    rule (:func:`select`): their points and runs, how many are clean, the rule's pick, its
    seeds, and whether it is the ``safe`` variant as first chosen (README, *The search*)."""
    results = load_searches(outs)
    per = points_table(results)
    point, values = select(results)
    clean = per[per["completed"] & (per["events"] == 0) & (per["overlaps"] == 0)]
    quiet = (results[AFTER_SPAWN[0]] == 0) & (results[AFTER_SPAWN[1]] == 0)
    safe = dict(get_variant("safe").options)
    same = all(
        (abs(values[k] - v) <= 1e-12 * abs(v)) if isinstance(v, float) else values[k] == v
        for k, v in safe.items()
    )
    lines = [
        "| points | runs | points with every seed completed | points clean on every seed "
        "| runs clean after spawn | the rule's pick | the pick is `safe` |",
        "|---:|---:|---:|---:|---:|---:|---|",
        f"| {len(per)} | {len(results)} | {int(per['completed'].sum())} | {len(clean)} "
        f"| {int(quiet.sum())} | {point} | {'yes' if same else 'no'} |",
        "",
        "| the pick's " + " | ".join(SPACE) + " |",
        "|" + "---:|" * len(SPACE),
        "| " + " | ".join(f"{values[k]:.4g}" if isinstance(values[k], float) else str(values[k])
                          for k in SPACE) + " |",
        "",
        "| the pick's seed | collision events after spawn | arrivals | status |",
        "|---:|---:|---:|---|",
    ]  # fmt: skip
    for r in results[results["point"] == point].itertuples():
        events = getattr(r, AFTER_SPAWN[0])
        lines.append(f"| {r.seed} | {events:.0f} | {r.arrivals:.0f} | {r.status} |")
    return "\n".join(lines) + "\n"


def timing_table(outs) -> str:
    """When the collisions of each run of a sweep (``outs[0]``) start, by ``bridge
    analyse``'s ``collisions.csv`` (every step traced): events, the first and the last
    start step, per seed (README, *After the evaluation*)."""
    lines = ["| seed | collision events | first starts at step | last starts at step |"]
    lines.append("|---:|---:|---:|---:|")
    for t in _trials(outs[0]).itertuples():
        starts = pd.read_csv(analysed(t.dir) / "collisions.csv")["t_start"]
        first, last = (f"{starts.min():.0f}", f"{starts.max():.0f}") if len(starts) else ("", "")
        lines.append(f"| {t.seed} | {len(starts)} | {first} | {last} |")
    return "\n".join(lines) + "\n"
