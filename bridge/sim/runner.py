"""A run with outputs: progress, checkpoints, summary, and a clean end whatever happens.

Shared by ``bridge kinematic`` and ``bridge run`` (SUMO). Interrupts (Ctrl-C, SIGTERM)
are honoured between steps, so the state written at the end is always consistent.
"""

from __future__ import annotations

import json
import math
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

from tqdm import tqdm

from bridge.core import jit as aot
from bridge.core.config import VERSION, RunConfig
from bridge.core.errors import BackendError, ConfigError, ModelDiverged
from bridge.core.world import Polygon
from bridge.model import contacts, kernels
from bridge.model.metrics import TAU_WINDOW
from bridge.model.network import trainable_parameters
from bridge.sim import lane
from bridge.sim.coupling import Coupling
from bridge.sim.divergence import restores_warning
from bridge.sim.recording import LossWriter, TraceWriter, loss_lines, write_json


@dataclass(frozen=True)
class RunResult:
    """How a run ended: ``status`` is completed, interrupted, diverged or error."""

    out: Path
    status: str
    summary: dict
    message: str = ""


def default_out() -> Path:
    return Path("runs") / datetime.now().strftime("%Y%m%d-%H%M%S-%f")


def prepare_out(out: Path, resume_to: int | None = None) -> Path:
    """Create the output folder; refuse one that already holds another run, or, resuming
    a run in it to the total ``resume_to``, one whose summary says it went further (its
    later steps would be lost; a run that crashed has no summary)."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"output path {out} exists and is not a folder")
    if (
        resume_to is None
        and out.is_dir()
        and any(
            (out / f).exists() for f in ("summary.json", "trace.parquet", "trace.partial.arrows")
        )
    ):
        raise ConfigError(f"output folder {out} already holds a run; choose another --out")
    done = _steps_done(out / "summary.json") if resume_to is not None else None
    if done is not None and done > resume_to:
        raise ConfigError(
            f"output folder {out} holds a run to step {done}: resuming it to step "
            f"{resume_to} would cut its later steps; give --steps {done} or more, or --out "
            "for another folder"
        )
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError(f"cannot create output folder {out}: {e.strerror}") from None
    return out


def _steps_done(summary: Path) -> int | None:
    """A run folder's ``steps_done`` by its summary; None: no readable summary."""
    try:
        return int(json.loads(summary.read_text())["steps_done"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def checkpoint_step(path: Path) -> int | None:
    """The step of ``checkpoint-<step>.npz``, else None."""
    stem = path.name.removeprefix("checkpoint-").removesuffix(".npz")
    if path.name.startswith("checkpoint-") and path.name.endswith(".npz") and stem.isdigit():
        return int(stem)
    return None


def write_checkpoint(coupling: Coupling, out: Path, keep: int) -> None:
    """``checkpoint-<step>.npz`` of the coupling's state, then the rotation.

    Once the new checkpoint is in place (written atomically), only the ``keep`` newest of
    those up to its step stay (0: all). Checkpoints of later steps, from an earlier run
    of the folder that this one resumed before its end, are left alone.
    """
    step = coupling.step_index
    coupling.checkpoint(out / f"checkpoint-{step}.npz")
    if not keep:
        return
    steps = sorted(
        k for k in map(checkpoint_step, out.glob("checkpoint-*.npz")) if k is not None and k <= step
    )
    for k in steps[:-keep]:
        (out / f"checkpoint-{k}.npz").unlink(missing_ok=True)


def will_compile(config: RunConfig) -> bool:
    """Whether the run's compiled functions are neither loaded nor in numba's disk cache
    (:func:`bridge.core.jit.compiles`).

    The threaded step (from ``kernels.PARALLEL_PAIRS`` pairs, ``config.world.n``² here;
    never in the build) counts from the start: a run's learners are there by its first
    steps. SUMO's cars are not known ahead; when they tip a step into the threaded one,
    :func:`bridge.model.kernels.step_outputs` says so then.
    """
    m = config.model
    # (the install's build holds the contacts)
    dispatchers = [] if aot.compiled() is not None else [contacts.overlapping_pairs]
    if m.resolved_kernel == "numba" and not kernels.has_built_step(m):
        dispatchers.append(kernels.step_serial)
    if m.resolved_kernel == "numba" and config.world.n**2 >= kernels.PARALLEL_PAIRS:
        dispatchers.append(kernels.step_parallel)
    return any(map(aot.compiles, dispatchers))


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
        backend_name, extra_summary: what ``summary.json`` says of the run beyond its
            configuration and metrics.
    """
    o = config.output
    resume = start_step if start_step > 0 else None
    # Interrupts are caught from here on, so a Ctrl-C during start-up (SUMO, compiling)
    # still ends with closed outputs.
    with _StopFlag() as stop:
        if will_compile(config):  # numba compiles on the first step (then cached on disk)
            aot.announce()
        trace = TraceWriter(out, o.flush_every, o.trace_every, resume_step=resume)
        try:
            coupling = make(trace)
        except BaseException:
            trace.abandon()
            raise
        books = _Books(coupling, out, o.keep_checkpoints, trace, o.flush_every, resume)
        t0 = time.perf_counter()
        done0 = coupling.step_index
        bar = tqdm(
            total=config.steps,
            initial=done0,
            disable=o.quiet or not sys.stderr.isatty(),
            unit="step",
            dynamic_ncols=True,
        )
        status, message = "completed", ""
        try:
            status, message = _steps(coupling, config, stop, books, bar)
        finally:
            bar.close()
            books.close()
            wall = time.perf_counter() - t0
            status, message, end = _end(coupling, status, message)
    steps_run = coupling.step_index - done0
    summary = {
        "status": status,
        "message": message,
        "backend": backend_name,
        "version": VERSION,
        "seed": config.seed,
        "config": config.to_dict(),
        # of the 754: what a one-step gradient can reach in this recurrence mode
        "trainable_parameters": trainable_parameters(
            config.model.recurrence, config.model.settle_steps
        ),
        "steps_done": coupling.step_index,
        "wall_time_s": wall,
        "steps_per_s": steps_run / wall if wall > 0 else None,
        "metrics": coupling.summary(),
        **coupling.headcount(),
        **coupling.divergence_summary(),
        "saturations": coupling.spinning.events,  # first seen at a trace row, each learner
        **(extra_summary or {}),
        **end,
    }
    note = plateau_note(summary["metrics"])
    if note:
        summary["loss_plateau_note"] = note
    # a run that lost learners or restored networks is no plain "completed": its message
    # says so
    message = summary["message"] = message or losses_warning(summary) or restores_warning(summary)
    write_json(out / "summary.json", summary)
    return RunResult(out, status, summary, message)


class _Books:
    """A running run's loss rows and checkpoints."""

    def __init__(
        self,
        coupling: Coupling,
        out: Path,
        keep: int,
        trace: TraceWriter,
        flush_every: int,
        resume: int | None,
    ) -> None:
        self.coupling, self.out, self.keep, self.trace = coupling, out, keep, trace
        self.losses = LossWriter(out, flush_every, resume_step=resume)
        self.written = coupling.metrics.steps

    def record_loss(self) -> None:
        # a burst's rows (Coupling.advance), then the step that ended it, if any: each
        # step records at most one row; one that raised after recording it (a host error)
        # still has it written
        m = self.coupling.metrics
        if m.steps - self.written > 1:
            for row in self.coupling.burst_rows.tolist():
                self.losses.write(self.written, row)
                self.written += 1
        if m.steps > self.written:
            self.losses.write(m.steps - 1, m.last)
            self.written = m.steps

    def checkpoint(self) -> None:
        # the loss and trace rows before the checkpoint's step reach the disk first:
        # after a crash, the resumed run keeps them (the loss rows are nowhere else)
        self.losses.flush()
        self.trace.flush()
        write_checkpoint(self.coupling, self.out, self.keep)

    def close(self) -> None:
        self.record_loss()
        self.losses.close()


def _steps(coupling: Coupling, config: RunConfig, stop: _StopFlag, books: _Books, bar):
    """Step to ``config.steps`` (or to an interrupt), checkpointing as asked and at the end;
    ``(status, message)`` of how it ended (diverged: a checkpoint of the last finite
    state; a host error: none of a half-done step)."""
    every = config.output.checkpoint_every
    # steps a call may take: grown while calls stay under 0.05 s (an interrupt waits for one)
    span = 2
    status, message = "completed", ""
    try:
        while coupling.step_index < config.steps:
            if stop.raised:
                status, message = "interrupted", f"interrupted at step {coupling.step_index}"
                break
            k = coupling.step_index
            limit = min(config.steps - k, span, every - k % every if every else span)
            t0 = time.perf_counter()
            bar.update(coupling.advance(limit))
            took = time.perf_counter() - t0
            if took < 0.05:
                span = min(lane.MOST, 2 * span)
            elif took > 0.2:
                span = max(1, span // 2)
            books.record_loss()
            k = coupling.step_index
            if every and k % every == 0 and k < config.steps:
                books.checkpoint()
        books.checkpoint()
    except ModelDiverged as e:
        status, message = "diverged", str(e)
        books.checkpoint()
    except BackendError as e:
        status, message = "error", str(e)
    return status, message


def _end(coupling: Coupling, status: str, message: str) -> tuple[str, str, dict]:
    """What the host knows at the end (e.g. SUMO: vehicles that never departed), not asked
    after a host error, which may have left it unusable; the coupling closed."""
    end = {}
    if status != "error" and hasattr(coupling.backend, "end_report"):
        try:
            end = coupling.backend.end_report()
        except BackendError as e:
            status, message = "error", str(e)
    if status != "error":
        end["saturated_at_end"] = coupling.saturated_ids()
    for event in end.get("learner_losses", ()):  # those found at the end: its step
        event.setdefault("step", coupling.step_index)
    coupling.close()
    return status, message, end


def plateau_note(metrics: dict) -> str:
    """Why the plateau's mean loss is missing ("" when it is there): the plateau is steps
    :data:`~bridge.model.metrics.TAU_WINDOW` to the end."""
    v, steps = metrics.get("loss_plateau"), metrics.get("steps", 0)
    if v is not None and not (isinstance(v, float) and math.isnan(v)):
        return ""
    if steps <= TAU_WINDOW:
        return f"the plateau is steps {TAU_WINDOW}-end; this run has {steps}"
    return f"no finite mean loss in steps {TAU_WINDOW}-{steps - 1} (a policy without a loss?)"


def losses_warning(summary: dict) -> str:
    """The one-line warning of a run in which the host took learners away ("" if none)."""
    n = summary.get("lost_learners") or 0
    if not n:
        return ""
    back = summary.get("restored_learners", 0)
    return (
        f"SUMO teleported, removed or refused {n} learner{'s' * (n != 1)} ({back} restored, "
        "each missing from SUMO for the steps it took); see learner_losses in summary.json"
    )


SUMMARY_ROWS = (
    ("steps", "steps_done", "{:d}"),
    ("wall time [s]", "wall_time_s", "{:.1f}"),
    ("steps/s", "steps_per_s", "{:.0f}"),
)
#: the comparison metrics of ``--evaluate`` (:mod:`bridge.sim.evaluation`), when present
EVALUATION_ROWS = (
    ("near-miss events", "near_miss_events", "{:d}"),
    ("near-miss pair-steps / 1000 car-steps", "near_miss_pair_steps_per_1000", "{:.3f}"),
    ("trip-time ratio to free flow", "trip_time_ratio", "{:.2f}"),
    ("path-length ratio to free flow", "path_length_ratio", "{:.2f}"),
    ("deadlock events", "deadlock_events", "{:d}"),
    ("deadlocked bodies", "deadlocked_bodies", "{:d}"),
    ("deadlocked at the end", "deadlocked_at_end", "{:d}"),
    ("all arrived at step", "all_arrived_step", "{:d}"),
    ("all-arrived ratio to free flow", "all_arrived_ratio", "{:.2f}"),
)
METRIC_ROWS = (
    ("tau [steps]", "tau", "{:.1f}"),
    ("mean loss, first step", "loss_initial", "{:.4f}"),
    ("mean loss, plateau (1000-end)", "loss_plateau", "{:.4f}"),
    ("arrivals", "arrivals", "{:d}"),
    ("share arrived at least once", "share_arrived", "{:.2f}"),
    ("mean trip time [steps]", "mean_trip_time", "{:.0f}"),
    ("collision events", "collision_events", "{:d}"),
    ("  of them at spawn (cars placed overlapping)", "spawn_overlaps", "{:d}"),
    ("collision events / 1000 car-steps", "collision_events_per_1000", "{:.3f}"),
    ("overlap pair-steps / 1000 car-steps", "overlap_pair_steps_per_1000", "{:.3f}"),
    ("collisions with SUMO vehicles", "vehicle_collision_events", "{:d}"),
    ("collisions with persons", "person_collision_events", "{:d}"),
    ("min centre distance", "min_centre_distance", "{:.1f}"),
)
PLATEAU_ROW = 2  # METRIC_ROWS' mean loss over the plateau
#: the walls' metrics (:mod:`bridge.model.walls`), in a world with walls
WALL_ROWS = (
    ("wall contact events", "wall_contact_events", "{:d}"),
    ("learner-steps touching a wall", "wall_contact_steps", "{:d}"),
    ("learner-steps outside the area", "steps_outside_area", "{:d}"),
)


def summary_table(summary: dict) -> str:
    """The short end-of-run table (a value that is missing or not finite: ``n/a``), with
    the evaluation metrics when the run evaluated."""
    rows = [(k, _shown(f, summary.get(key))) for k, key, f in SUMMARY_ROWS]
    m = summary["metrics"]
    rows += [(k, _shown(f, m.get(key))) for k, key, f in METRIC_ROWS]
    if m.get("tau_fit", "ok") != "ok":  # say so rather than print a meaningless number
        rows[len(SUMMARY_ROWS)] = ("tau [steps]", m["tau_fit"])
    elif m.get("tau_r2") is not None:
        rows[len(SUMMARY_ROWS)] = (
            "tau [steps]",
            f"{_shown('{:.1f}', m.get('tau'))} (R^2 {_shown('{:.2f}', m['tau_r2'])})",
        )
    note = plateau_note(m)
    if note:
        k = len(SUMMARY_ROWS) + PLATEAU_ROW
        rows[k] = (rows[k][0], f"n/a ({note})")
    if any(key in m for _, key, _ in EVALUATION_ROWS):
        rows += [(k, _shown(f, m.get(key))) for k, key, f in EVALUATION_ROWS]
    if "wall_contact_events" in m:
        rows.append(("walls", walls_said(summary.get("config", {}).get("world", {}))))
        rows += [(k, _shown(f, m.get(key))) for k, key, f in WALL_ROWS]
    if "learners" in summary:
        seen, end = summary["learners"], summary.get("learners_at_end")
        steps = summary.get("learner_steps")
        rows.append(
            ("learners in the metrics", f"{seen} ({end} at the end, {steps} learner-steps)")
        )
    speed = summary.get("learner_speed_mps")
    if speed and speed.get("learner_steps"):
        shown = [_shown("{:.2f}", speed.get(k)) for k in ("mean", "min", "max")]
        rows.append(("learner speed [m/s] mean (min-max)", f"{shown[0]} ({shown[1]}-{shown[2]})"))
    sensed = summary.get("sensed")
    if sensed is not None:
        rows.append(
            ("sensed SUMO vehicles / persons", f"{sensed['vehicles']} / {sensed['persons']}")
        )
    departed = summary.get("departed")
    if departed is not None and departed != sensed:
        rows.append(
            ("departed SUMO vehicles / persons", f"{departed['vehicles']} / {departed['persons']}")
        )
    never = summary.get("never_departed")
    if never is not None:
        rows.append(("never departed", _listed(never) if never else "none"))
    if m.get("waiting_for_start"):
        rows.append(("waiting for their start", _listed(m["waiting_for_start"])))
    if "lost_learners" in summary:
        rows += loss_lines(summary.get("learner_losses", ())) or [("learners lost", "none")]
    if "restores" in summary:
        rows.append(("networks restored", restores_warning(summary) or "none"))
    if "saturated_at_end" in summary:
        spin = summary["saturated_at_end"]
        rows.append(("saturated at the end (spinning)", _listed(spin) if spin else "none"))
    rows = _host_units(rows, summary)
    width = max(len(k) for k, _ in rows)
    lines = [f"status: {summary['status']}"]
    if summary.get("status") == "error":
        lines.append(f"  {summary.get('message', '')}")
    warning = losses_warning(summary)
    if warning:
        lines.append(f"  warning: {warning}")
    lines += [f"  {k.ljust(width)}  {v}" for k, v in rows]
    return "\n".join(lines)


def walls_said(world: dict) -> str:
    """What a run's walls were, from its resolved world (``summary.json``'s
    ``config.world``): the area's boundary when walled and the obstacles (a scenario's
    ``bridge.obstacle`` polygons and, with ``buildings`` on, the buildings that met the
    area), with their count of wall segments."""
    rings = [world["polygon"]] if world.get("walls") else []
    obstacles = list(world.get("obstacles") or ())
    rings += obstacles
    segments = sum(len(Polygon.from_points(r).vertices) for r in rings)
    said = ["the area's boundary"] if world.get("walls") else []
    said += [f"{len(obstacles)} obstacle{'s' * (len(obstacles) != 1)}"] if obstacles else []
    return f"{' and '.join(said) or 'none'} ({segments} wall segments)"


def _host_units(rows: list[tuple[str, str]], summary: dict) -> list[tuple[str, str]]:
    """A SUMO run's rows in model units also in the host's: the closest distance in
    metres, the trip time in seconds, and with sub-steps the SUMO steps beside the model
    steps (``steps_done`` counts model steps)."""
    scale_m, step_s = summary.get("scale_m"), summary.get("model_step_s")
    if scale_m is None or step_s is None:
        return rows
    m, k = summary["metrics"], summary.get("substeps") or 1
    out = []
    for label, text in rows:
        if label == "min centre distance" and text != "n/a":
            text = f"{text} ({m['min_centre_distance'] * scale_m:.2f} m)"
        elif label == "mean trip time [steps]" and text != "n/a":
            text = f"{text} ({m['mean_trip_time'] * step_s:.1f} s)"
        elif label == "steps" and k > 1:
            label, text = "model steps", f"{text} ({summary['steps_done'] // k} SUMO steps of {k})"
        out.append((label, text))
    return out


def _shown(f: str, v) -> str:
    """``v`` in the format ``f``; ``n/a`` for a missing or non-finite number."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    try:
        return f.format(v)
    except (ValueError, TypeError):
        return str(v)


def _listed(ids: list[str]) -> str:
    """Up to ten ids, then how many in all."""
    return ", ".join(ids[:10]) + (f", ... ({len(ids)} in all)" if len(ids) > 10 else "")
