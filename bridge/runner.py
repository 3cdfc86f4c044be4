"""A run with outputs: progress, checkpoints, summary, and a clean end whatever happens.

Shared by ``bridge kinematic`` and ``bridge run`` (SUMO). Interrupts (Ctrl-C, SIGTERM)
are honoured between steps, so the state written at the end is always consistent.
"""

from __future__ import annotations

import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

from tqdm import tqdm

from bridge import __version__
from bridge.config import ConfigError, RunConfig
from bridge.coupling import Coupling, ModelDiverged
from bridge.recording import TraceWriter, write_json


@dataclass(frozen=True)
class RunResult:
    """How a run ended: ``status`` is completed, interrupted or diverged."""

    out: Path
    status: str
    summary: dict
    message: str = ""


def default_out() -> Path:
    return Path("runs") / datetime.now().strftime("%Y%m%d-%H%M%S-%f")


def prepare_out(out: Path, resuming: bool) -> Path:
    """Create the output folder; refuse one that already holds another run."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"output path {out} exists and is not a folder")
    if not resuming and out.is_dir() and any(
        (out / f).exists() for f in ("summary.json", "trace.parquet", "trace.partial.arrows")
    ):
        raise ConfigError(f"output folder {out} already holds a run; choose another --out")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError(f"cannot create output folder {out}: {e.strerror}") from None
    return out


class _StopFlag:
    """SIGINT/SIGTERM set a flag; the loop stops between two steps."""

    def __init__(self) -> None:
        self.raised = False
        self._old = {}

    def __enter__(self):
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._old[sig] = signal.signal(sig, self._handle)
            except ValueError:  # not the main thread
                pass
        return self

    def _handle(self, signum, frame) -> None:
        self.raised = True

    def __exit__(self, *exc) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


def execute(
    make: Callable[[TraceWriter], Coupling],
    config: RunConfig,
    out: Path,
    start_step: int = 0,
    backend_name: str = "kinematic",
    extra_summary: dict | None = None,
) -> RunResult:
    """Build the coupling with its trace, run to ``config.steps``, write the summary.

    Args:
        make: builds the coupling given the trace writer (so a failed build leaves no
            half-written trace behind: the writer is closed and removed).
        config: the run's configuration (``config.steps`` is the total step count).
        out: prepared output folder.
        start_step: first step (non-zero on resume).
    """
    o = config.output
    resume = start_step if start_step > 0 else None
    # Interrupts are caught from here on, so a Ctrl-C during start-up (SUMO, compiling)
    # still ends with closed outputs.
    with _StopFlag() as stop:
        trace = TraceWriter(out, o.flush_every, o.trace_every, resume_step=resume)
        try:
            coupling = make(trace)
        except BaseException:
            trace.abandon()
            raise
        status, message = "completed", ""
        t0 = time.perf_counter()
        done0 = coupling.step_index
        bar = tqdm(
            total=config.steps, initial=done0, disable=o.quiet or not sys.stderr.isatty(),
            unit="step", dynamic_ncols=True,
        )  # fmt: skip
        try:
            while coupling.step_index < config.steps:
                if stop.raised:
                    status, message = "interrupted", f"interrupted at step {coupling.step_index}"
                    break
                coupling.step()
                bar.update(1)
                k = coupling.step_index
                if o.checkpoint_every and k % o.checkpoint_every == 0 and k < config.steps:
                    coupling.checkpoint(out / f"checkpoint-{k}.npz")
            coupling.checkpoint(out / f"checkpoint-{coupling.step_index}.npz")
        except ModelDiverged as e:
            status, message = "diverged", str(e)
            coupling.checkpoint(out / f"checkpoint-{coupling.step_index}.npz")
        finally:
            bar.close()
            wall = time.perf_counter() - t0
            coupling.close()
    steps_run = coupling.step_index - done0
    summary = {
        "status": status,
        "message": message,
        "backend": backend_name,
        "version": __version__,
        "seed": config.seed,
        "config": config.to_dict(),
        "steps_done": coupling.step_index,
        "wall_time_s": wall,
        "steps_per_s": steps_run / wall if wall > 0 else None,
        "metrics": coupling.summary(),
        **(extra_summary or {}),
    }
    write_json(out / "summary.json", summary)
    return RunResult(out, status, summary, message)


SUMMARY_ROWS = (
    ("steps", "steps_done", "{:d}"),
    ("wall time [s]", "wall_time_s", "{:.1f}"),
    ("steps/s", "steps_per_s", "{:.0f}"),
)
METRIC_ROWS = (
    ("tau [steps]", "tau", "{:.1f}"),
    ("mean loss, first step", "loss_initial", "{:.4f}"),
    ("mean loss, plateau (1000-end)", "loss_plateau", "{:.4f}"),
    ("arrivals", "arrivals", "{:d}"),
    ("share arrived at least once", "share_arrived", "{:.2f}"),
    ("mean trip time [steps]", "mean_trip_time", "{:.0f}"),
    ("collision events", "collision_events", "{:d}"),
    ("collision events / 1000 car-steps", "collision_events_per_1000", "{:.3f}"),
    ("overlap pair-steps / 1000 car-steps", "overlap_pair_steps_per_1000", "{:.3f}"),
    ("collisions with sensed cars", "sensed_collision_events", "{:d}"),
    ("min centre distance", "min_centre_distance", "{:.1f}"),
)


def summary_table(summary: dict) -> str:
    """The short end-of-run table."""

    def fmt(f, v):
        if v is None:
            return "n/a"
        try:
            return f.format(v)
        except (ValueError, TypeError):
            return str(v)

    rows = [(k, fmt(f, summary.get(key))) for k, key, f in SUMMARY_ROWS]
    m = summary["metrics"]
    rows += [(k, fmt(f, m.get(key))) for k, key, f in METRIC_ROWS]
    width = max(len(k) for k, _ in rows)
    lines = [f"status: {summary['status']}"]
    lines += [f"  {k.ljust(width)}  {v}" for k, v in rows]
    return "\n".join(lines)
