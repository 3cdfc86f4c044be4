"""``bridge sweep SPEC.toml``: a spec's trials (or its search) on the sweep engine, then its
report; ``bridge sweep --bench``: the engine's speed case."""

from __future__ import annotations

import shlex
import sys
import time
from pathlib import Path

from bridge.core.errors import ConfigError
from bridge.experiments.flags import EXIT_FAILED, EXIT_INTERRUPTED
from bridge.experiments.options import SweepOptions
from bridge.experiments.report import write_report
from bridge.experiments.search import run_search
from bridge.experiments.spec import expand, load_spec
from bridge.experiments.sweep import counts_line, interrupted, run_trials, status_counts
from bridge.experiments.sweep_bench import bench_report, sweep_bench
from bridge.sim.recording import write_json


def sweep_command(o: SweepOptions) -> int:
    """Run a spec into ``--out`` (finished trials there are reused), write ``table.md`` and
    the figures, print the counts; exit 1 if a trial failed."""
    if o.bench:
        return bench_command(o)
    spec = load_spec(o.spec)  # every trial validated: exit 2 before any starts
    out = Path(o.out) if o.out else Path("runs") / f"sweep-{Path(o.spec).stem}"
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} exists and is not a folder")
    e = o.engine
    timeout = e.timeout if e.timeout is not None else spec.timeout_s
    try:
        if spec.search is not None:
            df = run_search(spec, out, e.address, e.cpus, timeout, o.quiet)
        else:
            df = run_trials(
                expand(spec), out, address=e.address, cpus=e.cpus, timeout_s=timeout, quiet=o.quiet
            )
    except KeyboardInterrupt:
        print(interrupted("sweep", out), file=sys.stderr)
        return EXIT_INTERRUPTED
    write_report(df, spec, out, command_line(o))
    counts = status_counts(df["status"])
    if not o.quiet:
        print((out / "table.md").read_text())
    print(counts_line(counts, out))
    return EXIT_FAILED if counts["failed"] else 0


def command_line(o: SweepOptions) -> str:
    """The command that reruns the sweep, for its report."""
    given = (
        ("--out", o.out),
        ("--address", o.engine.address),
        ("--cpus", o.engine.cpus),
        ("--timeout", o.engine.timeout),
    )
    flags = [x for flag, v in given if v is not None for x in (flag, str(v))]
    return shlex.join(["python", "-m", "bridge", "sweep", o.spec, *flags])


def bench_command(o: SweepOptions) -> int:
    """``--bench``: the speed case into ``--out``, its lines printed, ``bench.json``."""
    out = Path(o.out) if o.out else Path("runs") / time.strftime("sweep-bench-%Y%m%d-%H%M%S")
    r = sweep_bench(out, o.bench_trials, o.bench_steps, o.engine.cpus, o.bench_rounds)
    print(bench_report(r))
    write_json(out / "bench.json", r)
    return 0
