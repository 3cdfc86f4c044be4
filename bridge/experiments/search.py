"""A sweep's ``[search]``: Optuna over the spec's ``[search.space]`` on the sweep engine.

Each search point is the grid of trials its values give (e.g. its seeds); its objective
and constraint values are the means over its completed trials (:func:`point_values`).
Points are asked ``concurrency`` at a time and told in ask order, so the search is
deterministic for its seed and a rerun replays the finished batches from their folders.
``points.parquet`` holds one row per point, its Pareto-best (:func:`pareto_front`) marked.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from bridge.experiments.spec import DIVERGED_SHARE, Range, Search, Spec, Trial, expand
from bridge.experiments.sweep import Engine, engine, finished_row, read_results

if TYPE_CHECKING:  # imported where used, with Optuna
    import pandas as pd


def _distribution(r: Range):
    import optuna

    if r.choices:
        return optuna.distributions.CategoricalDistribution(list(r.choices))
    if r.integer:
        return optuna.distributions.IntDistribution(int(r.low), int(r.high), log=r.log)
    return optuna.distributions.FloatDistribution(float(r.low), float(r.high), log=r.log)


def _study(s: Search):
    """A fresh Optuna study with the search's sampler and directions."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    samplers = {
        "random": optuna.samplers.RandomSampler,
        "nsga2": optuna.samplers.NSGAIISampler,
        "tpe": optuna.samplers.TPESampler,
    }
    directions = ["minimize" if m == "min" else "maximize" for m in s.modes]
    return optuna.create_study(directions=directions, sampler=samplers[s.sampler](seed=s.seed))


def point_values(rows: Sequence[dict], metrics: Sequence[str]) -> dict:
    """A search point's objective and constraint values: each metric's mean over the
    point's completed trials, and the share that diverged."""
    done = [r for r in rows if r["status"] == "completed"]
    out = {DIVERGED_SHARE: sum(r["status"] == "diverged" for r in rows) / max(1, len(rows))}
    for m in metrics:
        if m == DIVERGED_SHARE:  # a share of the point's trials, not a trial's metric
            continue
        v = [float(r[m]) for r in done if r.get(m) is not None and np.isfinite(float(r[m]))]
        out[m] = float(np.mean(v)) if v else math.nan
    return out


def run_search(
    spec: Spec, out: Path, address=None, cpus=None, timeout_s=None, quiet=False
) -> pd.DataFrame:
    """Run the spec's search on the engine; every trial's row, in order (and
    ``points.parquet`` in ``out``).

    Args:
        spec: a spec with ``[search]``.
        out, address, cpus, timeout_s, quiet: as :func:`bridge.experiments.sweep.run_trials`.
    """
    import pandas as pd

    s = spec.search
    study = _study(s)
    dists = {k: _distribution(r) for k, r in s.space.items()}
    per_point = len(expand(spec, extra={k: r.endpoints()[0] for k, r in s.space.items()}))
    batch = s.concurrency or cpus or os.cpu_count() or 1
    points: list[dict] = []
    out.mkdir(parents=True, exist_ok=True)
    previous = read_results(out)
    prev = {r["trial"]: r for r in previous.to_dict("records")} if len(previous) else {}
    with engine([], out, address, cpus, timeout_s, quiet, expected=s.trials * per_point) as eng:
        while len(points) < s.trials:
            asked = [study.ask(dists) for _ in range(min(batch, s.trials - len(points)))]
            groups = [_point_trials(spec, t, eng, out, prev) for t in asked]
            eng.run([tr for g in groups for tr in g])
            for t, trials in zip(asked, groups, strict=True):
                points.append(_tell(study, s, t, [eng.rows[tr.name] for tr in trials]))
            eng.save()
    _write_points(points, s, out)
    return pd.DataFrame([eng.rows[n] for n in eng.order])


def _point_trials(spec: Spec, asked, eng: Engine, out: Path, previous: dict) -> list[Trial]:
    """The trials of one asked point; those an earlier run of the spec finished are
    reused from their folders."""
    trials = expand(spec, extra=asked.params, labels={"point": asked.number})
    for tr in trials:
        r = finished_row(tr, out / tr.name, previous.get(tr.name))
        if r is not None and tr.name not in eng.rows:
            eng.rows[tr.name] = {**r, "point": asked.number}
            eng.progress.add(r)
    return trials


def _tell(study, s: Search, asked, rows: list[dict]) -> dict:
    """Tell Optuna one point's values and constraints; its ``points.parquet`` row."""
    import optuna

    bounds = list(s.constraints)
    vals = point_values(rows, sorted(set(s.metrics) | {m for m, _, _ in bounds}))
    cons = [(vals[m] - b) if op == "<=" else (b - vals[m]) for m, op, b in bounds]
    cons = [c if np.isfinite(c) else math.inf for c in cons]
    for (m, op, b), c in zip(bounds, cons, strict=True):  # feasible when <= 0 (Optuna's)
        asked.set_constraint(f"{m} {op} {b:g}", c)
    objective = [vals[m] for m in s.metrics]
    if all(np.isfinite(objective)):
        study.tell(asked, objective if len(objective) > 1 else objective[0])
        state = "complete"
    else:
        study.tell(asked, state=optuna.trial.TrialState.FAIL)
        state = "failed"
    feasible = all(c <= 0 for c in cons)
    return {"point": asked.number, **asked.params, **vals, "feasible": feasible, "state": state}


def _write_points(points: list[dict], s: Search, out: Path) -> None:
    """``points.parquet``: one row per point, ``best`` = on the feasible Pareto front."""
    import pandas as pd

    best = set()
    feasible = [p for p in points if p["feasible"] and p["state"] == "complete"]
    if feasible:
        ys = np.array([[p[m] for m in s.metrics] for p in feasible])
        best = {feasible[i]["point"] for i in pareto_front(ys, s.modes)}
    pts = pd.DataFrame(points)
    pts["best"] = pts["point"].isin(best)
    tmp = out / "points.parquet.tmp"
    pts.to_parquet(tmp, index=False)
    os.replace(tmp, out / "points.parquet")


def pareto_front(values: np.ndarray, modes: Sequence[str]) -> list[int]:
    """Indices of the non-dominated rows of ``values [P, M]`` (``min``/``max`` per column);
    for one column, the best row(s)."""
    v = np.asarray(values, dtype=float) * np.array([1.0 if m == "min" else -1.0 for m in modes])
    keep = []
    for i in range(len(v)):
        dominated = np.any(np.all(v <= v[i], axis=1) & np.any(v < v[i], axis=1))
        if not dominated:
            keep.append(i)
    return keep
