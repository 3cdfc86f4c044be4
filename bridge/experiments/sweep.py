"""The sweep engine: many runs on Ray, resumable, from one laptop to a cluster.

The engine is :func:`run_trials` (trials -> one results row each); ``bridge sweep``
(:mod:`bridge.experiments.sweep_command`) feeds it the trials of a spec
(:mod:`bridge.experiments.spec`) or, with ``[search]``, Optuna's suggestions batch by batch
(:mod:`bridge.experiments.search`); ``bridge reproduce`` and ``bridge compare`` are front
ends on it too.

- A trial runs through the command's own body (``bridge kinematic`` or ``bridge run``,
  :mod:`bridge.experiments.runs`, ``--quiet``), its options parsed from the command line
  the trial stands for, so its folder and ``summary.json`` are exactly what the command
  writes. Kinematic trials run in Ray's reused worker processes; a SUMO trial is a task
  with ``max_calls=1``, so Ray gives it a worker process of its own (libsumo holds one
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

A trial's worker imports this module (for :func:`run_trial`) and never pandas.
"""

from __future__ import annotations

import collections
import contextlib
import io
import json
import logging
import math
import os
import shutil
import socket
import sys
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from bridge.core.config import VERSION
from bridge.core.errors import ConfigError
from bridge.experiments import runs
from bridge.experiments.flags import OMP_WAIT_POLICY, parse_command
from bridge.experiments.spec import Trial, keys_to_flags, kinematic_keys, sumo_keys
from bridge.sumo.files import read_sumocfg

if TYPE_CHECKING:  # imported where used: a trial never needs pandas (0.3 s a process)
    import pandas as pd

FINAL = ("completed", "diverged")
STATUSES = ("completed", "diverged", "failed", "timeout")
#: the engine writes ``results.parquet`` at most this often while trials finish (at the
#: end always); a killed sweep's rerun reads the rows it missed from the trials' folders
SAVE_EVERY_S = 2.0
RESULTS = "results.parquet"
RAY_RETRIES = 1  # a worker process that dies (not a Python error) is retried once by Ray


# -- what the commands say at the end -------------------------------------------------


def status_counts(statuses) -> dict[str, int]:
    """How many trials ended in each of :data:`STATUSES`."""
    statuses = list(statuses)
    return {s: statuses.count(s) for s in STATUSES}


def counts_line(counts: dict[str, int], out: Path) -> str:
    """``"40 trials: 38 completed, 2 diverged, 0 failed, 0 timeout; outputs in OUT"``."""
    every = ", ".join(f"{v} {k}" for k, v in counts.items())
    return f"{sum(counts.values())} trials: {every}; outputs in {out}"


def interrupted(command: str, out: Path) -> str:
    """What a sweep or comparison stopped by Ctrl-C says: its finished trials are kept."""
    return (
        f"bridge {command}: interrupted; finished trials are kept in {out} (rerun the same "
        "command to continue)"
    )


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
        "--",
        "--output-prefix",
        sumo_output_prefix(trial),
    ]


def sumo_output_prefix(trial: Trial) -> str:
    """SUMO's ``--output-prefix`` for a SUMO trial: the sumocfg's own prefix, then the
    trial's name and a dot. Every SUMO output the scenario names (tripinfo, summary,
    detectors, logs) is then a file of the trial's, beside the scenario's own (SUMO puts
    the prefix before a path's last part): trials running at once would otherwise write,
    and overwrite, the same files."""
    own = read_sumocfg(trial.scenario).values.get("output-prefix", "")
    return f"{own}{trial.name}."


#: the body of each command a trial runs
BODIES = {"kinematic": runs.kinematic_command, "run": runs.run_command}


def run_trial(trial: Trial, directory: str) -> dict:
    """Run one trial (in a Ray worker) and return its results row.

    A Python error is a ``failed`` row with its message, never an exception: the sweep
    goes on.
    """
    os.environ.setdefault("OMP_WAIT_POLICY", OMP_WAIT_POLICY)  # as the command line does
    # one CPU per trial (Ray schedules by CPUs); torch (1.4 s to import) only if loaded:
    # the compiled kernel never needs it, and a trial that does import it starts so
    os.environ["OMP_NUM_THREADS"] = "1"
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)
    d = Path(directory)
    if d.exists():
        shutil.rmtree(d)  # a run that was killed before it ended
    t0 = time.perf_counter()
    err, rc, message = io.StringIO(), None, ""
    command, *argv = trial_argv(trial, d)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            rc = BODIES[command](parse_command(command, argv))
    except ConfigError as e:  # as the command line says it
        message = f"bridge {command}: error: {e}"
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
        warnings="\n".join(s.get("warnings") or ()),
        backend=s.get("backend", trial.kind),
        version=s.get("version", VERSION),
        steps_done=s.get("steps_done"),
        wall_time_s=s.get("wall_time_s"),
        steps_per_s=s.get("steps_per_s"),
        trial_time_s=trial_time_s,
        dir=str(directory),
    )
    for k, v in s.get("metrics", {}).items():
        row.setdefault(k, math.nan if v is None else v)  # "steps" of the metrics: steps_done
    return row


def warnings_once(values) -> list[str]:
    """Every warning of the rows' ``warnings`` cells (:func:`trial_row`'s, one per line;
    missing or NaN in rows written before it) once, in order."""
    said = (w for v in values if isinstance(v, str) for w in v.splitlines() if w)
    return list(dict.fromkeys(said))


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


def run_trials(trials: Sequence[Trial], out: Path, **where) -> pd.DataFrame:
    """Run every trial not finished in ``out`` yet; one row per trial, in order.

    Args:
        trials: from :func:`bridge.experiments.spec.expand` (or built by a front end).
        out: the sweep folder: ``<out>/<trial.name>/`` per trial and ``results.parquet``.
        where: :func:`engine`'s ``address``, ``cpus``, ``timeout_s`` (a trial still running
            after this is cancelled: status ``timeout``) and ``quiet``.

    Returns:
        the rows (columns: trial, labels, resolved keys, status, message, metrics, times).
    """
    import pandas as pd

    names = [t.name for t in trials]
    if len(set(names)) != len(names):
        raise ConfigError("two trials have the same folder name")
    with engine(trials, out, **where) as eng:
        if eng.dispatcher is not None:
            eng.run(trials)
    return pd.DataFrame([eng.rows[n] for n in names])
