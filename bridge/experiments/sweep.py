"""``bridge sweep``: many runs on Ray, resumable, from one laptop to a cluster.

The engine is :func:`run_trials` (trials -> one results row each); ``bridge sweep`` feeds
it the trials of a spec (:mod:`bridge.experiments.spec`) or, with ``[search]``, Optuna's
suggestions batch by batch; ``bridge reproduce`` is a front end on it too.

- A trial runs through the command's own code path (``bridge kinematic`` or ``bridge run``
  in-process, ``--quiet``), so its folder and ``summary.json`` are exactly what the
  command writes. Kinematic trials run in Ray's reused worker processes; a SUMO trial is a
  task with ``max_calls=1``, so Ray gives it a worker process of its own (libsumo holds one
  simulation per process).
- Nothing finished is lost: a trial is finished when its folder holds a ``summary.json``
  with status completed or diverged (or the last ``results.parquet`` says it timed out),
  and a rerun into the same ``--out`` reuses it. ``results.parquet`` is replaced
  atomically every :data:`SAVE_EVERY_S` while trials end, at once after a timeout and at
  the end, so a sweep killed at any moment loses only the trials that were running (a
  rerun reads the rows the table missed from their folders); their half-written folders
  are removed when they run again.
- At most as many trials are submitted as there are CPUs for them (Ray's pattern for
  bounding pending tasks), so a trial's submission is its start and the per-trial
  timeout (``ray.cancel(force=True)``) measures its own run only.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import io
import json
import logging
import math
import os
import shlex
import shutil
import socket
import sys
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from bridge import __version__
from bridge.core.errors import ConfigError
from bridge.experiments.spec import (
    DIVERGED_SHARE,
    Spec,
    Trial,
    expand,
    keys_to_flags,
    kinematic_keys,
    load_spec,
    sumo_keys,
)

if TYPE_CHECKING:  # imported where used: Ray's workers import this module for run_trial,
    import pandas as pd  # and a trial never needs pandas (0.3 s a process)

FINAL = ("completed", "diverged")
STATUSES = ("completed", "diverged", "failed", "timeout")
#: the engine writes ``results.parquet`` at most this often while trials finish (at the
#: end always); a killed sweep's rerun reads the rows it missed from the trials' folders
SAVE_EVERY_S = 2.0
RESULTS = "results.parquet"
#: Metrics shown in ``table.md`` and the figures (a search's own metrics are added).
TABLE_METRICS = (
    "tau",
    "loss_plateau",
    "arrivals",
    "share_arrived",
    "collision_events_per_1000",
    "min_centre_distance",
)
RAY_RETRIES = 1  # a worker process that dies (not a Python error) is retried once by Ray


# -- one trial, in a worker --------------------------------------------------------------


def trial_argv(trial: Trial, directory: Path) -> list[str]:
    """The command line that runs ``trial`` into ``directory``."""
    if trial.scenario is None:
        flags = keys_to_flags(trial.keys, kinematic_keys())
        return ["kinematic", *flags, "--quiet", "--out", str(directory)]
    run_actions, _ = sumo_keys()
    run = {k: v for k, v in trial.keys.items() if k in run_actions}
    sets = [
        x
        for k, v in trial.keys.items()
        if k not in run_actions
        for x in ("--set", f"{k}={v!r}" if isinstance(v, float) else f"{k}={v}")
    ]
    return [
        "run",
        trial.scenario,
        *keys_to_flags(run, run_actions),
        *sets,
        "--quiet",
        "--out",
        str(directory),
    ]


def run_trial(trial: Trial, directory: str) -> dict:
    """Run one trial (in a Ray worker) and return its results row.

    A Python error is a ``failed`` row with its message, never an exception: the sweep
    goes on.
    """
    from bridge.cli import main

    # one CPU per trial (Ray schedules by CPUs); torch (1.4 s to import) only if loaded:
    # the compiled kernel never needs it, and a trial that does import it starts so
    os.environ["OMP_NUM_THREADS"] = "1"
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)
    d = Path(directory)
    if d.exists():
        shutil.rmtree(d)  # a run that was killed before it ended
    t0 = time.perf_counter()
    err, rc = io.StringIO(), None
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            rc = main(trial_argv(trial, d))
        message = ""
    except Exception as e:  # noqa: BLE001 - a crashed trial is recorded, the sweep goes on
        message = f"{type(e).__name__}: {e}"
    except SystemExit as e:
        message = f"exit {e.code}"
    elapsed = time.perf_counter() - t0
    where = {"host": socket.gethostname(), "pid": os.getpid()}
    summary = _read_summary(d)
    if summary is not None and summary.get("status") in FINAL:
        return {**trial_row(trial, d, summary, trial_time_s=elapsed), **where}
    lines = err.getvalue().strip().splitlines()
    tail = message or (lines[-1] if lines else f"exit {rc}, no summary")
    if summary is not None and not message:
        tail = f"{summary.get('status')}: {summary.get('message') or tail}"
    return {
        **trial_row(trial, d, None, status="failed", message=tail, trial_time_s=elapsed),
        **where,
    }


def _read_summary(directory: Path) -> dict | None:
    try:
        return json.loads((directory / "summary.json").read_text())
    except (OSError, ValueError):
        return None


def trial_row(
    trial: Trial,
    directory: Path,
    summary: dict | None,
    status: str | None = None,
    message: str = "",
    trial_time_s: float | None = None,
) -> dict:
    """One results row: labels, every resolved key, status, message, metrics, timings."""
    # a label wins over a key of the same name (reproduce's ``variant`` names its variant)
    row = {"trial": trial.name, **trial.labels}
    row.update({k: v for k, v in trial.resolved.items() if k not in trial.labels})
    s = summary or {}
    row.update(
        status=status or s.get("status"),
        message=message or s.get("message", ""),
        backend=s.get("backend", trial.kind),
        version=s.get("version", __version__),
        steps_done=s.get("steps_done"),
        wall_time_s=s.get("wall_time_s"),
        steps_per_s=s.get("steps_per_s"),
        trial_time_s=trial_time_s,
        dir=str(directory),
    )
    for k, v in s.get("metrics", {}).items():
        row.setdefault(k, math.nan if v is None else v)  # "steps" of the metrics: steps_done
    return row


def finished_row(trial: Trial, directory: Path, previous: dict | None) -> dict | None:
    """The row of a trial finished by an earlier sweep into the same folder, or None."""
    s = _read_summary(directory)
    if s is not None and s.get("status") in FINAL:
        cfg = s.get("config", {})
        if cfg.get("steps") == trial.resolved.get("steps") and cfg.get(
            "seed"
        ) == trial.resolved.get("seed"):
            prev = previous or {}
            row = trial_row(trial, directory, s, trial_time_s=prev.get("trial_time_s"))
            return {**row, "host": prev.get("host"), "pid": prev.get("pid")}
    if previous is not None and previous.get("status") == "timeout":
        return dict(previous)
    return None


# -- Ray ---------------------------------------------------------------------------------


@contextlib.contextmanager
def ray_session(address: str | None = None, cpus: int | None = None):
    """A Ray to run on: the one already initialised, a cluster at ``address``, or a local
    one sized to ``cpus`` (default: this machine's), shut down at the end."""
    import ray

    if ray.is_initialized():
        yield ray
        return
    kw = dict(include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING)
    try:
        if address is None:
            # "local": a new Ray of our own even if this machine runs a cluster (ray start);
            # trials exchange only small rows, so a small object store spares the memory
            ray.init(
                address="local",
                num_cpus=cpus or os.cpu_count() or 1,
                object_store_memory=200 * 1024**2,
                **kw,
            )
        else:
            ray.init(address=address, **kw)
    except (ConnectionError, RuntimeError, ValueError) as e:
        where = "a local Ray" if address is None else f"the Ray cluster at {address}"
        raise ConfigError(f"cannot start {where}: {str(e).splitlines()[0]}") from None
    try:
        yield ray
    finally:
        ray.shutdown()


@dataclass
class Dispatcher:
    """Trials on Ray, at most ``slots`` at a time, each cancelled past ``timeout_s``."""

    out: Path
    slots: int
    timeout_s: float | None = None
    _remote: object = None
    _sumo: object = None
    _running: dict = field(default_factory=dict)  # ref -> (trial, start time)

    def __post_init__(self) -> None:
        import ray

        self._remote = ray.remote(num_cpus=1, max_retries=RAY_RETRIES)(run_trial)
        # max_calls=1: the worker process exits after its trial (libsumo: one simulation
        # per process), so every SUMO trial gets a fresh one
        self._sumo = ray.remote(num_cpus=1, max_retries=RAY_RETRIES, max_calls=1)(run_trial)

    @property
    def free(self) -> int:
        return self.slots - len(self._running)

    @property
    def busy(self) -> bool:
        return bool(self._running)

    def submit(self, trial: Trial) -> None:
        remote = self._remote if trial.scenario is None else self._sumo
        ref = remote.remote(trial, str(self.out / trial.name))
        self._running[ref] = (trial, time.perf_counter())

    def wait(self, poll_s: float = 1.0) -> list[dict]:
        """The rows of the trials that ended (completed, failed or timed out)."""
        import ray

        if not self._running:
            return []
        now = time.perf_counter()
        wait_s = poll_s
        if self.timeout_s is not None:
            left = min(t0 + self.timeout_s - now for _, t0 in self._running.values())
            wait_s = max(0.0, min(poll_s, left))
        done, _ = ray.wait(list(self._running), num_returns=1, timeout=wait_s)
        rows = []
        for ref in done:
            trial, t0 = self._running.pop(ref)
            try:
                rows.append(ray.get(ref))
            except Exception as e:  # noqa: BLE001 - a dead worker, a lost node: recorded
                msg = str(e).strip().splitlines()
                rows.append(
                    trial_row(
                        trial,
                        self.out / trial.name,
                        None,
                        status="failed",
                        message=f"{type(e).__name__}: {msg[0] if msg else ''}",
                        trial_time_s=time.perf_counter() - t0,
                    )
                )
        if self.timeout_s is not None:
            now = time.perf_counter()
            for ref, (trial, t0) in list(self._running.items()):
                if now - t0 >= self.timeout_s:
                    ray.cancel(ref, force=True)
                    del self._running[ref]
                    rows.append(
                        trial_row(
                            trial,
                            self.out / trial.name,
                            None,
                            status="timeout",
                            message=f"no result after {self.timeout_s:g} s",
                            trial_time_s=now - t0,
                        )
                    )
        return rows

    def cancel_all(self) -> None:
        import ray

        for ref in self._running:
            ray.cancel(ref, force=True)
        self._running.clear()


class Progress:
    """One bar over trials with ETA and live counts of diverged, failed and timed-out."""

    def __init__(self, total: int, done: Iterable[dict], quiet: bool) -> None:
        from tqdm import tqdm

        done = list(done)
        self.counts = {s: sum(r["status"] == s for r in done) for s in STATUSES[1:]}
        self.bar = tqdm(
            total=total,
            initial=len(done),
            unit="trial",
            dynamic_ncols=True,
            disable=quiet or not sys.stderr.isatty(),
            desc="sweep",
        )
        self._show()

    def _show(self) -> None:
        self.bar.set_postfix_str(", ".join(f"{k} {v}" for k, v in self.counts.items()))

    def add(self, row: dict) -> None:
        if row["status"] in self.counts:
            self.counts[row["status"]] += 1
        self.bar.update(1)
        self._show()

    def close(self) -> None:
        self.bar.close()


# -- the engine --------------------------------------------------------------------------


def read_results(out: Path) -> pd.DataFrame:
    """``results.parquet`` of a sweep folder (empty if there is none or it is unreadable)."""
    import pandas as pd

    try:
        return pd.read_parquet(out / RESULTS)
    except (OSError, ValueError):
        return pd.DataFrame()


def write_results(rows: Sequence[dict], out: Path) -> pd.DataFrame:
    """Every row so far into ``results.parquet``, replaced atomically."""
    import pandas as pd

    df = pd.DataFrame(list(rows))
    for c in df.columns:  # a column of None and strings, or mixed numbers: one type
        if (
            df[c].dtype == object
            and df[c].map(lambda v: isinstance(v, float | int) and not isinstance(v, bool)).any()
        ):
            if not df[c].map(lambda v: isinstance(v, str)).any():
                df[c] = pd.to_numeric(df[c])
    tmp = out / (RESULTS + ".tmp")
    df.to_parquet(tmp, index=False)
    os.replace(tmp, out / RESULTS)
    return df


@dataclass
class Engine:
    """State of one sweep: its rows (finished and reused), the dispatcher, the bar."""

    out: Path
    dispatcher: Dispatcher | None
    progress: Progress
    rows: dict = field(default_factory=dict)  # name -> row
    order: list = field(default_factory=list)
    # (when, seconds it took) of the last write
    _saved: tuple = field(default=(-math.inf, 0.0), init=False, repr=False)

    def run(self, trials: Sequence[Trial]) -> list[dict]:
        """Run the trials not finished yet; the rows of all of them, in order."""
        todo = [t for t in trials if t.name not in self.rows]
        names = [t.name for t in trials]
        known = set(self.order)
        self.order += [n for n in names if n not in known]
        queue = collections.deque(todo)

        def fill() -> None:
            while queue and self.dispatcher.free > 0:
                self.dispatcher.submit(queue.popleft())

        fill()
        while self.dispatcher.busy:
            rows = self.dispatcher.wait()
            for row in rows:
                self.rows[row["trial"]] = row
                self.progress.add(row)
            fill()  # the freed CPUs get their next trials before the table is written
            if rows:
                # a timeout's row is in the table only (a rerun would run it again); any
                # other row a rerun finds again from its trial's folder
                self.save(force=any(r["status"] == "timeout" for r in rows))
        return [self.rows[n] for n in names]

    def save(self, force: bool = True) -> None:
        """Every row so far into ``results.parquet``; unless ``force``, only if the last
        write is older than :data:`SAVE_EVERY_S` or 20 times what that write took (each
        write takes the CPU a trial runs on: ~15 ms for 40 rows here, O(rows) each)."""
        now = time.perf_counter()
        if not force and now - self._saved[0] < max(SAVE_EVERY_S, 20 * self._saved[1]):
            return
        write_results([self.rows[n] for n in self.order if n in self.rows], self.out)
        self._saved = (now, time.perf_counter() - now)


@contextlib.contextmanager
def engine(
    trials: Sequence[Trial],
    out: Path,
    address: str | None = None,
    cpus: int | None = None,
    timeout_s: float | None = None,
    quiet: bool = False,
    expected: int | None = None,
):
    """An :class:`Engine` with the rows of ``trials`` already finished in ``out``; Ray is
    started only if something is left to run."""
    out.mkdir(parents=True, exist_ok=True)
    previous = read_results(out)
    prev = {r["trial"]: r for r in previous.to_dict("records")} if len(previous) else {}
    rows = {}
    for t in trials:
        r = finished_row(t, out / t.name, prev.get(t.name))
        if r is not None:
            rows[t.name] = r
    progress = Progress(expected or len(trials), rows.values(), quiet)
    eng = Engine(out, None, progress, rows, [t.name for t in trials])
    try:
        if len(rows) == len(trials) and expected is None:
            yield eng
            return
        with ray_session(address, cpus) as ray:
            slots = int(ray.cluster_resources().get("CPU", 1))
            if cpus is not None:
                slots = min(slots, cpus)
            eng.dispatcher = Dispatcher(out, max(1, slots), timeout_s)
            try:
                yield eng
            finally:
                eng.dispatcher.cancel_all()
    finally:
        progress.close()
        if eng.rows:
            eng.save()


def run_trials(
    trials: Sequence[Trial],
    out: Path,
    address: str | None = None,
    cpus: int | None = None,
    timeout_s: float | None = None,
    quiet: bool = False,
) -> pd.DataFrame:
    """Run every trial not finished in ``out`` yet; one row per trial, in order.

    Args:
        trials: from :func:`bridge.experiments.spec.expand` (or built by a front end).
        out: the sweep folder: ``<out>/<trial.name>/`` per trial and ``results.parquet``.
        address: a Ray cluster (``auto``, ``ray://host:10001``); None: a local Ray.
        cpus: size of the local Ray, or the most CPUs used on a cluster.
        timeout_s: a trial still running after this is cancelled (status ``timeout``).

    Returns:
        the rows (columns: trial, labels, resolved keys, status, message, metrics, times).
    """
    import pandas as pd

    names = [t.name for t in trials]
    if len(set(names)) != len(names):
        raise ConfigError("two trials have the same folder name")
    with engine(trials, out, address, cpus, timeout_s, quiet) as eng:
        if eng.dispatcher is not None:
            eng.run(trials)
    return pd.DataFrame([eng.rows[n] for n in names])


# -- search ------------------------------------------------------------------------------


def _distribution(r):
    import optuna

    if r.choices:
        return optuna.distributions.CategoricalDistribution(list(r.choices))
    if r.integer:
        return optuna.distributions.IntDistribution(int(r.low), int(r.high), log=r.log)
    return optuna.distributions.FloatDistribution(float(r.low), float(r.high), log=r.log)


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
    """Optuna over ``[search.space]``, ``batch`` points at a time (each point: its grid of
    trials, e.g. seeds); every batch is told in ask order, so the search is deterministic
    for its seed and a rerun replays the finished batches from their folders."""
    import optuna
    import pandas as pd

    s = spec.search
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    bounds = list(s.constraints)
    if s.sampler == "random":
        sampler = optuna.samplers.RandomSampler(seed=s.seed)
    elif s.sampler == "nsga2":
        sampler = optuna.samplers.NSGAIISampler(seed=s.seed)
    else:
        sampler = optuna.samplers.TPESampler(seed=s.seed)
    directions = ["minimize" if m == "min" else "maximize" for m in s.modes]
    study = optuna.create_study(directions=directions, sampler=sampler)
    dists = {k: _distribution(r) for k, r in s.space.items()}
    per_point = len(expand(spec, extra={k: r.endpoints()[0] for k, r in s.space.items()}))
    batch = s.concurrency or cpus or os.cpu_count() or 1
    metrics = set(s.metrics) | {m for m, _, _ in bounds}
    points: list[dict] = []
    out.mkdir(parents=True, exist_ok=True)
    previous = read_results(out)
    prev = {r["trial"]: r for r in previous.to_dict("records")} if len(previous) else {}
    with engine([], out, address, cpus, timeout_s, quiet, expected=s.trials * per_point) as eng:
        # trials of earlier runs of this spec are reused, found by their folders
        done = 0
        while done < s.trials:
            asked = [study.ask(dists) for _ in range(min(batch, s.trials - done))]
            groups = []
            for t in asked:
                labels = {"point": t.number}
                trials = expand(spec, extra=t.params, labels=labels)
                for tr in trials:
                    r = finished_row(tr, out / tr.name, prev.get(tr.name))
                    if r is not None and tr.name not in eng.rows:
                        eng.rows[tr.name] = {**r, "point": t.number}
                        eng.progress.add(r)
                groups.append(trials)
            eng.run([tr for g in groups for tr in g])
            for t, trials in zip(asked, groups, strict=True):
                rows = [eng.rows[tr.name] for tr in trials]
                vals = point_values(rows, sorted(metrics))
                cons = [(vals[m] - b) if op == "<=" else (b - vals[m]) for m, op, b in bounds]
                cons = [c if np.isfinite(c) else math.inf for c in cons]
                for i, c in enumerate(cons):  # feasible when <= 0 (Optuna's convention)
                    t.set_constraint(f"{bounds[i][0]} {bounds[i][1]} {bounds[i][2]:g}", c)
                objective = [vals[m] for m in s.metrics]
                feasible = all(c <= 0 for c in cons)
                if all(np.isfinite(objective)):
                    study.tell(t, objective if len(objective) > 1 else objective[0])
                    state = "complete"
                else:
                    study.tell(t, state=optuna.trial.TrialState.FAIL)
                    state = "failed"
                points.append(
                    {"point": t.number, **t.params, **vals, "feasible": feasible, "state": state}
                )
            done += len(asked)
            eng.save()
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
    return pd.DataFrame([eng.rows[n] for n in eng.order])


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


# -- reports -----------------------------------------------------------------------------


def mean_sd(values, fmt: str) -> str:
    """``mean ± sd`` (sample sd) of the finite values, one value alone, or — for none."""
    import pandas as pd

    v = pd.to_numeric(pd.Series(values), errors="coerce").dropna().astype(float)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return "—"
    if len(v) == 1:
        return fmt.format(v.iloc[0])
    return f"{fmt.format(v.mean())} ± {fmt.format(v.std(ddof=1))}"


def _fmt(metric: str) -> str:
    return {
        "tau": "{:.0f}",
        "arrivals": "{:.0f}",
        "share_arrived": "{:.2f}",
        "collision_events_per_1000": "{:.2f}",
        "min_centre_distance": "{:.1f}",
    }.get(metric, "{:.3g}")


def configuration_table(df: pd.DataFrame, axes: Sequence[str], metrics: Sequence[str]) -> str:
    """Markdown: one line per configuration (the axes but ``seed``), mean ± sd over its
    completed trials (a diverged trial is counted, its metrics left out), status counts."""
    keys = [a for a in axes if a != "seed" and a in df.columns]
    head = keys + ["trials"] + list(metrics) + ["diverged", "failed", "timeout"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    groups = df.groupby(keys, sort=False, dropna=False) if keys else [((), df)]
    for values, g in groups:
        values = values if isinstance(values, tuple) else (values,)
        ok = g[g["status"] == "completed"]
        cells = [f"`{v}`" for v in values] + [str(len(g))]
        cells += [mean_sd(ok[m], _fmt(m)) if m in ok else "—" for m in metrics]
        cells += [f"{(g['status'] == s).sum()}/{len(g)}" for s in ("diverged", "failed", "timeout")]
        lines.append("| " + " | ".join(cells) + " |")
    notes = [
        f"- `{r['trial']}`: {r['status']} — {r['message']}"
        for _, r in df[df["status"].isin(["diverged", "failed", "timeout"])].iterrows()
    ]
    return "\n".join(lines) + ("\n\n" + "\n".join(notes) if notes else "")


def write_report(df: pd.DataFrame, spec: Spec, out: Path, command: str = "") -> list[Path]:
    """``table.md`` and the figures of a finished sweep."""
    import pandas as pd

    from bridge.analysis.figures import metric_axis_figure, pareto_figure
    from bridge.experiments.reproduce import git_commit

    metrics = list(dict.fromkeys([*(spec.search.metrics if spec.search else ()), *TABLE_METRICS]))
    metrics = [m for m in metrics if m in df.columns]
    axes = [a for a in spec.axes if a in df.columns]
    text = [
        f"# Sweep {spec.path.name}",
        "",
        f"Generated by `{command or 'bridge sweep'}` at commit "
        f"{git_commit(Path(__file__).parent)}; {len(df)} trials, mean ± sd over "
        "the completed trials of each configuration.",
        "",
        configuration_table(df, axes, metrics),
    ]
    written = []
    pts_path = out / "points.parquet"
    if spec.search is not None and pts_path.exists():
        pts = pd.read_parquet(pts_path)
        s = spec.search
        cols = ["point", *s.space, *s.metrics, DIVERGED_SHARE, "feasible", "state", "best"]
        text += [
            "",
            f"## Search ({s.sampler}, {s.trials} points, "
            + ", ".join(f"{m} {o}" for m, o in zip(s.metrics, s.modes, strict=True))
            + (
                ", constraints " + ", ".join(f"{m} {op} {b:g}" for m, op, b in s.constraints)
                if s.constraints
                else ""
            )
            + ")",
            "",
            markdown(pts[[c for c in cols if c in pts]]),
        ]
        if len(s.metrics) == 2:
            written.append(pareto_figure(pts, s.metrics, s.modes, out / "pareto.png"))
    for axis in axes:
        if axis == "seed" or df[axis].nunique(dropna=False) < 2:
            continue
        written.append(metric_axis_figure(df, axis, metrics, out / f"metrics-vs-{axis}.png"))
    text += [""] + [f"![{p.stem}]({p.name})" for p in written]
    (out / "table.md").write_text("\n".join(text) + "\n")
    return [out / "table.md", *written]


def markdown(df: pd.DataFrame) -> str:
    """A plain Markdown table (numbers to 4 significant digits)."""

    def cell(v) -> str:
        if isinstance(v, float | np.floating):
            return f"{v:.4g}"
        return str(v)

    lines = ["| " + " | ".join(map(str, df.columns)) + " |", "|" + "---|" * len(df.columns)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join(lines)


# -- the speed case ----------------------------------------------------------------------


def bench_trials(count: int = 40, steps: int = 3000) -> list[Trial]:
    """``count`` paper-world trials (seeds 0..count-1) of ``steps`` steps, trace every 10."""
    from bridge.experiments.spec import parse_spec

    spec = parse_spec(
        {"base": {"steps": steps, "trace_every": 10}, "grid": {"seed": list(range(count))}},
        Path("bench.toml"),
    )
    return expand(spec)


def bench_share(out: str, index: int, stride: int, count: int, steps: int) -> None:
    """Trials ``index::stride`` of :func:`bench_trials` back to back (one plain process of
    the bench's parallel baseline)."""
    for t in bench_trials(count, steps)[index::stride]:
        run_trial(t, str(Path(out) / t.name))


def _bench_serial(trials: Sequence[Trial], out: Path) -> dict:
    t0 = time.perf_counter()
    rows = [run_trial(t, str(out / "serial" / t.name)) for t in trials]
    serial = time.perf_counter() - t0
    loops = np.array([r["wall_time_s"] for r in rows])
    outside = np.array([r["trial_time_s"] for r in rows]) - loops
    return {
        "serial_s": serial,
        "loop_serial_s": float(loops.sum()),
        "engine_serial_s": float(outside.mean()),
    }


def _bench_processes(out: Path, cpus: int, count: int, steps: int) -> dict:
    import subprocess

    code = (
        "import sys; from bridge.experiments.sweep import bench_share; bench_share(*sys.argv[1:2], "
        "*map(int, sys.argv[2:]))"
    )
    t0 = time.perf_counter()
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-c",
                code,
                str(out / "processes"),
                str(i),
                str(cpus),
                str(count),
                str(steps),
            ]
        )
        for i in range(cpus)
    ]
    if any(p.wait() for p in procs):
        raise RuntimeError("sweep bench: a baseline process failed")
    return {"processes_s": time.perf_counter() - t0}


def _bench_sweep(trials: Sequence[Trial], out: Path, cpus: int) -> dict:
    t0 = time.perf_counter()
    with ray_session(None, cpus):
        start = time.perf_counter() - t0
        t1 = time.perf_counter()
        rows = run_trials(trials, out / "sweep", cpus=cpus, quiet=True)
        sweep = time.perf_counter() - t1
        t2 = time.perf_counter()
    stop = time.perf_counter() - t2
    bad = rows[~rows["status"].isin(FINAL)]
    if len(bad):  # the ratio would compare unequal work
        raise RuntimeError(
            f"sweep bench: {len(bad)} trials did not finish: {bad['message'].iloc[0]}"
        )
    return {
        "ray_start_s": start,
        "sweep_s": sweep,
        "ray_stop_s": stop,
        "total_s": start + sweep + stop,
        "loop_sweep_s": float(rows["wall_time_s"].sum()),
        "engine_s": float((rows["trial_time_s"] - rows["wall_time_s"]).mean()),
        # each CPU's time between trials: worker start and imports, dispatch, the wait
        # for the last trial; per trial
        "idle_s": float(sweep * cpus - rows["trial_time_s"].sum()) / len(rows),
        "diverged": int((rows["status"] == "diverged").sum()),
    }


RATIOS = ("ratio_issue", "ratio_startup_scaled", "ratio_processes")


def sweep_bench(
    out: Path, count: int = 40, steps: int = 3000, cpus: int | None = None, rounds: int = 1
) -> dict:
    """The speed case: ``count`` trials (a) back to back in this process, (b) split over
    ``cpus`` plain Python processes started at once (same work, same load, no Ray), (c)
    through :func:`run_trials` on a fresh local Ray; ``rounds`` times, in the order a, b, c
    and then c, b, a and so on, so that a slow phase of the machine does not fall on one
    variant only.

    Ratios, per round: ``issue`` = (c without Ray's start-up, with its shut-down) / (a /
    cpus), the issue's "at most 1.3 × (back to back / 2) + Ray's start-up" as a ratio;
    ``startup_scaled`` = (c, start-up included) / (a / cpus + start-up), which scales the
    start-up too (laxer by 0.3 × start-up against 1.3; reported before round 5);
    ``processes`` = (c without start-up and shut-down) / (b): what Ray adds over plain
    processes on the same loaded machine. ``engine_s`` is the mean per-trial time outside
    the run loop (set-up, writing) in (c), beside the same in (a); ``idle_s`` is the CPUs'
    time in (c) outside every trial (worker start, imports, dispatch, the wait for the
    last trial), per trial. Faithful
    trials that diverge stop early in every variant alike (the same seeds).

    Returns:
        ``trials, steps, cpus``, ``rounds`` (a list: each round's times and ratios) and
        each ratio's median over the rounds.
    """
    trials = bench_trials(count, steps)
    cpus = cpus or os.cpu_count() or 1
    warm = bench_trials(1, 10)[0]
    run_trial(warm, str(out / "warm-up"))  # compile (numba cache) outside the timings
    variants = {
        "serial": lambda d: _bench_serial(trials, d),
        "processes": lambda d: _bench_processes(d, cpus, count, steps),
        "sweep": lambda d: _bench_sweep(trials, d, cpus),
    }
    results = []
    for k in range(rounds):
        d = out / f"round-{k + 1}" if rounds > 1 else out
        r: dict = {}
        for name in list(variants)[:: 1 if k % 2 == 0 else -1]:
            r.update(variants[name](d))
        r["ratio_issue"] = (r["total_s"] - r["ray_start_s"]) / (r["serial_s"] / cpus)
        r["ratio_startup_scaled"] = r["total_s"] / (r["serial_s"] / cpus + r["ray_start_s"])
        r["ratio_processes"] = r["sweep_s"] / r["processes_s"]
        results.append(r)
    medians = {q: float(np.median([r[q] for r in results])) for q in RATIOS}
    return {"trials": count, "steps": steps, "cpus": cpus, "rounds": results, **medians}


def bench_report(b: dict) -> str:
    """The bench's lines: each round's, then the medians."""
    cpus = b["cpus"]
    lines = [
        f"{b['trials']} paper-world trials x {b['steps']} steps, {cpus} CPUs, "
        f"{len(b['rounds'])} round(s):"
    ]
    for k, r in enumerate(b["rounds"], 1):
        lines += [
            f"round {k} ({r['diverged']} diverged, in every variant alike):",
            f"  back to back in one process      {r['serial_s']:7.1f} s "
            f"(run loops {r['loop_serial_s']:.1f} s)",
            f"  {cpus} plain processes at once       {r['processes_s']:7.1f} s",
            f"  bridge sweep on a fresh Ray      {r['total_s']:7.1f} s = start-up "
            f"{r['ray_start_s']:.1f} + trials {r['sweep_s']:.1f} + shut-down "
            f"{r['ray_stop_s']:.1f} (run loops {r['loop_sweep_s']:.1f} s)",
            f"  (sweep - start-up) / (back to back / {cpus}) = {r['ratio_issue']:.2f}",
            f"  sweep / (back to back / {cpus} + start-up) = {r['ratio_startup_scaled']:.2f}",
            f"  sweep trials / plain processes    = {r['ratio_processes']:.2f}",
            f"  per trial outside the run loop: {r['engine_s']:.3f} s in the sweep, "
            f"{r['engine_serial_s']:.3f} s back to back; a CPU's time between trials "
            f"{r['idle_s']:.3f} s a trial",
        ]
    each = ", ".join(f"{r['ratio_issue']:.2f}" for r in b["rounds"])
    lines += [
        f"median over the rounds ({each}): (sweep - start-up) / (back to back / {cpus}) "
        f"= {b['ratio_issue']:.2f} (the issue's target: <= 1.3); trials / plain "
        f"processes = {b['ratio_processes']:.2f}"
    ]
    return "\n".join(lines)


# -- the command -------------------------------------------------------------------------


def add_engine_flags(p: argparse.ArgumentParser, timeout_note: str = "") -> None:
    """``--address``, ``--cpus``, ``--timeout``: where and how the engine runs trials (the
    flags of ``bridge sweep`` and ``bridge compare``)."""
    p.add_argument(
        "--address",
        default=None,
        help="join a Ray cluster (auto, ray://host:10001); default: a local Ray",
    )
    p.add_argument(
        "--cpus",
        type=int,
        default=None,
        help="size of the local Ray (default: this machine's CPUs), or the most "
        "CPUs used on a cluster",
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=None,
        metavar="S",
        help="per-trial timeout in seconds, a trial past it is a timeout row" + timeout_note,
    )


def check_engine_flags(a: argparse.Namespace) -> None:
    """The engine flags' ranges (ConfigError naming the flag)."""
    if a.cpus is not None and a.cpus < 1:
        raise ConfigError(f"--cpus must be >= 1, got {a.cpus}")
    if a.timeout is not None and not a.timeout > 0:
        raise ConfigError(f"--timeout must be > 0 seconds, got {a.timeout}")


def add_sweep_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", nargs="?", metavar="SPEC.toml", help="the sweep specification")
    p.add_argument("--out", default=None, help="sweep folder (default: runs/sweep-<spec>)")
    add_engine_flags(p, timeout_note=" (overrides the spec's timeout_s)")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no table")
    p.add_argument(
        "--bench",
        action="store_true",
        help="the speed case: 40 paper-world trials of 3000 steps, back to back "
        "against the sweep (no SPEC)",
    )
    p.add_argument(
        "--bench-rounds",
        type=int,
        default=3,
        help="--bench: rounds, alternating the order of the variants",
    )
    p.add_argument("--bench-trials", type=int, default=40, help=argparse.SUPPRESS)
    p.add_argument("--bench-steps", type=int, default=3000, help=argparse.SUPPRESS)


def sweep_command(a: argparse.Namespace) -> int:
    check_engine_flags(a)
    if a.bench:
        out = Path(a.out) if a.out else Path("runs") / time.strftime("sweep-bench-%Y%m%d-%H%M%S")
        if min(a.bench_trials, a.bench_steps, a.bench_rounds) < 1:
            raise ConfigError("--bench-rounds, --bench-trials and --bench-steps must be >= 1")
        r = sweep_bench(out, a.bench_trials, a.bench_steps, a.cpus, a.bench_rounds)
        print(bench_report(r))
        from bridge.sim.recording import write_json

        write_json(out / "bench.json", r)
        return 0
    if a.spec is None:
        raise ConfigError("give a SPEC.toml (or --bench)")
    spec = load_spec(a.spec)  # every trial validated: exit 2 before any starts
    out = Path(a.out) if a.out else Path("runs") / f"sweep-{Path(a.spec).stem}"
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} exists and is not a folder")
    timeout = a.timeout if a.timeout is not None else spec.timeout_s
    command = shlex.join(
        ["python", "-m", "bridge", "sweep", a.spec]
        + [
            x
            for flag, v in (
                ("--out", a.out),
                ("--address", a.address),
                ("--cpus", a.cpus),
                ("--timeout", a.timeout),
            )
            if v is not None
            for x in (flag, str(v))
        ]
    )
    try:
        if spec.search is not None:
            df = run_search(spec, out, a.address, a.cpus, timeout, a.quiet)
        else:
            df = run_trials(expand(spec), out, a.address, a.cpus, timeout, a.quiet)
    except KeyboardInterrupt:
        print(
            f"bridge sweep: interrupted; finished trials are kept in {out} (rerun the same "
            "command to continue)",
            file=sys.stderr,
        )
        return 130
    write_report(df, spec, out, command.strip())
    counts = {s: int((df["status"] == s).sum()) for s in STATUSES}
    if not a.quiet:
        print((out / "table.md").read_text())
    print(
        f"{len(df)} trials: "
        + ", ".join(f"{v} {k}" for k, v in counts.items())
        + f"; outputs in {out}"
    )
    return 1 if counts["failed"] else 0
