"""``bridge sweep --bench``: the speed case of the sweep engine.

The same paper-world trials back to back in one process, split over plain processes,
through the engine on a fresh local Ray (and the first of them alone, through the engine
on its own fresh Ray), and both through the engine on one Ray started before them, in
alternating order over rounds; the ratios say what Ray adds
(:func:`sweep_bench`, :func:`bench_report`).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from bridge.experiments.spec import Trial, expand, parse_spec
from bridge.experiments.sweep import FINAL, ray_session, run_trial, run_trials


def bench_trials(count: int = 40, steps: int = 3000) -> list[Trial]:
    """``count`` paper-world trials (seeds 0..count-1) of ``steps`` steps, trace every 10."""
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
    code = (
        "import sys; from bridge.experiments.sweep_bench import bench_share; "
        "bench_share(*sys.argv[1:2], *map(int, sys.argv[2:]))"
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
    _finished(rows)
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


def _finished(rows) -> None:
    bad = rows[~rows["status"].isin(FINAL)]
    if len(bad):  # the ratio would compare unequal work
        raise RuntimeError(
            f"sweep bench: {len(bad)} trials did not finish: {bad['message'].iloc[0]}"
        )


def _bench_running_ray(trials: Sequence[Trial], out: Path, cpus: int) -> dict:
    """The sweep of all, then the first trial's sweep alone, on one Ray started before
    both (as ``ray start --head`` and ``sweep --address auto`` would have it): neither pays
    Ray's start-up or shut-down; the sweep of all starts its workers, the sweep of one
    then finds one idle, so their difference keeps every worker's start."""
    with ray_session(None, cpus):
        t0 = time.perf_counter()
        rows = run_trials(trials, out / "running" / "all", cpus=cpus, quiet=True)
        t1 = time.perf_counter()
        run_trials(trials[:1], out / "running" / "one", cpus=cpus, quiet=True)
        t2 = time.perf_counter()
    _finished(rows)
    return {"running_s": t1 - t0, "running_one_s": t2 - t1}


RATIOS = (
    "ratio_issue",
    "ratio_running",
    "ratio_less_startup",
    "ratio_startup_scaled",
    "ratio_processes",
    "ratio_floor",
)


def _bench_sweep_of_one(trials: Sequence[Trial], out: Path, cpus: int) -> dict:
    """A sweep of the first trial alone on a fresh Ray: what a sweep costs beyond its
    trials' work (Ray's start-up and shut-down, the first worker's start)."""
    r = _bench_sweep(trials[:1], out / "one", cpus)
    return {f"one_{k}": r[k] for k in ("total_s", "ray_start_s", "sweep_s", "ray_stop_s")}


def sweep_bench(
    out: Path, count: int = 40, steps: int = 3000, cpus: int | None = None, rounds: int = 1
) -> dict:
    """The speed case: ``count`` trials (a) back to back in this process, (b) split over
    ``cpus`` plain Python processes started at once (same work, same load, no Ray), (c)
    through :func:`run_trials` on a fresh local Ray, (d) the first trial alone through
    :func:`run_trials` on its own fresh Ray, (e) on one Ray started before both, the
    trials through :func:`run_trials` and then the first alone
    (:func:`_bench_running_ray`); ``rounds`` times, in the order a, b, c, d, e and then
    e, d, c, b, a and so on, so that a slow phase of the machine does not fall on one
    variant only.

    Ratios, per round: ``issue`` = (c - d) / (a / cpus), the target "(sweep of 40 - sweep
    of 1) <= 1.3 x (back to back / 2)" as a ratio; ``running`` = the same of (e), with no
    Ray start-up or shut-down in either term; ``less_startup`` = (c without Ray's
    start-up, with its shut-down) / (a / cpus), the earlier form of the target;
    ``startup_scaled`` = (c, start-up included) / (a / cpus + start-up), which scales the
    start-up too (laxer by 0.3 × start-up against 1.3);
    ``processes`` = (c without start-up and shut-down) / (b): what Ray adds over plain
    processes on the same loaded machine; ``floor`` = (b) / (a / cpus): what the machine
    itself gives for the same work split over its CPUs with no engine at all, each
    process paying its own start-up as a Ray worker does. ``engine_s`` is the mean
    per-trial time outside the run loop (set-up, writing) in (c), beside the same in (a);
    ``idle_s`` is the CPUs' time in (c) outside every trial (worker start, imports,
    dispatch, the wait for the last trial), per trial. Faithful trials that diverge stop
    early in every variant alike (the same seeds).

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
        "sweep of one": lambda d: _bench_sweep_of_one(trials, d, cpus),
        "running Ray": lambda d: _bench_running_ray(trials, d, cpus),
    }
    results = []
    for k in range(rounds):
        d = out / f"round-{k + 1}" if rounds > 1 else out
        r: dict = {}
        for name in list(variants)[:: 1 if k % 2 == 0 else -1]:
            r.update(variants[name](d))
        r["ratio_issue"] = (r["total_s"] - r["one_total_s"]) / (r["serial_s"] / cpus)
        r["ratio_running"] = (r["running_s"] - r["running_one_s"]) / (r["serial_s"] / cpus)
        r["ratio_less_startup"] = (r["total_s"] - r["ray_start_s"]) / (r["serial_s"] / cpus)
        r["ratio_startup_scaled"] = r["total_s"] / (r["serial_s"] / cpus + r["ray_start_s"])
        r["ratio_processes"] = r["sweep_s"] / r["processes_s"]
        r["ratio_floor"] = r["processes_s"] / (r["serial_s"] / cpus)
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
            f"  {cpus} plain processes at once       {r['processes_s']:7.1f} s "
            f"(/ (back to back / {cpus}) = {r['ratio_floor']:.2f}: no engine at all)",
            f"  bridge sweep on a fresh Ray      {r['total_s']:7.1f} s = start-up "
            f"{r['ray_start_s']:.1f} + trials {r['sweep_s']:.1f} + shut-down "
            f"{r['ray_stop_s']:.1f} (run loops {r['loop_sweep_s']:.1f} s)",
            f"  a sweep of one trial on a fresh Ray {r['one_total_s']:5.1f} s = start-up "
            f"{r['one_ray_start_s']:.1f} + trial {r['one_sweep_s']:.1f} + shut-down "
            f"{r['one_ray_stop_s']:.1f}",
            f"  on one running Ray: the sweep {r['running_s']:.1f} s, then a sweep of one "
            f"{r['running_one_s']:.1f} s",
            f"  (sweep - sweep of one) / (back to back / {cpus}) = {r['ratio_issue']:.2f} on "
            f"fresh Rays, {r['ratio_running']:.2f} on one running Ray",
            f"  (sweep - start-up) / (back to back / {cpus}) = {r['ratio_less_startup']:.2f}",
            f"  sweep / (back to back / {cpus} + start-up) = {r['ratio_startup_scaled']:.2f}",
            f"  sweep trials / plain processes    = {r['ratio_processes']:.2f}",
            f"  per trial outside the run loop: {r['engine_s']:.3f} s in the sweep, "
            f"{r['engine_serial_s']:.3f} s back to back; a CPU's time between trials "
            f"{r['idle_s']:.3f} s a trial",
        ]
    each = ", ".join(f"{r['ratio_issue']:.2f}" for r in b["rounds"])
    running = ", ".join(f"{r['ratio_running']:.2f}" for r in b["rounds"])
    lines += [
        f"median over the rounds: (sweep - sweep of one) / (back to back / {cpus}) "
        f"(target: <= 1.3) = {b['ratio_issue']:.2f} on fresh Rays ({each}), "
        f"{b['ratio_running']:.2f} on one running Ray ({running}); (sweep - start-up) / "
        f"(back to back / {cpus}) = {b['ratio_less_startup']:.2f}; trials / plain "
        f"processes = {b['ratio_processes']:.2f}; plain processes / (back to back / {cpus}) "
        f"= {b['ratio_floor']:.2f}"
    ]
    return "\n".join(lines)
