"""The search for a learned variant that lasts: screen candidates, then the long runs.

Why the ``stabilised`` variant diverges (paper world, seed 3, step 150 899): one particle's
hidden state h grows geometrically until it overflows, and the W update that reads it
overflows with it. Over the run every particle's W drifts (median 2-norm of W 3.3 at step
10^4, 7.0 at 1.5 * 10^5: nothing pulls it back), and with it the spectral radius of the
recurrent block W_hh (median 0.54 -> 0.95; 22 of 50 particles above 1 by step 1.4 * 10^5).
In elman mode h_t = ReLU(W_hx x + W_hh h_{t-1} + b_h) is carried, so once W_hh's radius on
the ReLU-active neurons passes 1, h grows by that factor every step (particle 47:
max |h| = 0.24 at step 1.4 * 10^5, 1.1e249 at 1.5 * 10^5, inf at 150 899). Inputs are
bounded (log1p) and the gradient is clipped: neither is the cause.

The candidates (:data:`CANDIDATES`) come from that mechanism; the rule that picks one
(:data:`RULE`) was fixed before any candidate ran. ``python -m bridge.experiments.lasting
screen OUT`` runs the screen (rerunnable: a run whose ``summary.json`` exists is read, not
rerun); ``python -m bridge.experiments.lasting long OUT`` runs the pick (the ``lasting``
variant of :mod:`bridge.core.variants`) to :data:`LONG_STEPS` on seeds 0-2 with
checkpoints, resuming from the newest checkpoint a folder holds.
"""

from __future__ import annotations

import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

#: the stabilised variant's options, which every candidate keeps
STABILISED = ("--inputs", "log1p", "--grad-clip", "1", "--lambda1", "3e7", "--lambda2", "3e7")
#: (name, extra flags, why), in the order of preference the rule reads
CANDIDATES = (
    ("settle-3", ("--recurrence", "settle-3"), "no carried h (h^0 = 0 each step): all 754 train"),
    ("sync", ("--recurrence", "sync"), "W_hh never trained, stays at its initial radius ~0.5"),
    ("eta-0.05", ("--eta", "0.05"), "elman, W drifts 10x slower: the mechanism only delayed"),
)
SEEDS = (0, 1, 2)
SCREEN_STEPS = 1_000_000
LONG_STEPS = 10_000_000
RULE = (
    "A candidate passes the screen when each of seeds 0, 1, 2 runs SCREEN_STEPS steps of the "
    "paper's world (N = 50, 5000 x 5000) to status completed with on_diverge = stop. The "
    "pick is the first passing candidate in CANDIDATES' order: those that remove the "
    "mechanism (a carried h whose recurrent block drifts past radius 1) come before those "
    "that only slow it, since a slowed drift can pass 10^6 steps and still fail at 10^7. "
    "The pick then runs LONG_STEPS steps on seeds 0, 1, 2."
)


def command(flags: tuple[str, ...], seed: int, steps: int, out: Path) -> list[str]:
    """The ``bridge kinematic`` command line of one run (trace thinned to every 10^4th
    step; a checkpoint every 10^6 steps); resumed from ``out``'s newest checkpoint where
    it has one (the checkpoint keeps the flags and seed)."""
    last = newest_checkpoint(out) if out.exists() else None
    start = ["--resume", str(last)] if last is not None else [*flags, "--seed", str(seed)]
    return [
        sys.executable, "-m", "bridge", "kinematic", *start, "--steps", str(steps),
        "--out", str(out), "--trace-every", "10000", "--checkpoint-every", "1000000",
        "--keep-checkpoints", "2", "--quiet",
    ]  # fmt: skip


def newest_checkpoint(out: Path) -> Path | None:
    """The checkpoint of the highest step in ``out``, or None."""
    found = sorted(out.glob("checkpoint-*.npz"), key=lambda p: int(p.stem.split("-")[1]))
    return found[-1] if found else None


def run_one(flags: tuple[str, ...], seed: int, steps: int, out: Path) -> dict:
    """One run to ``steps``, resumed from its newest checkpoint if it has one, read back
    if it already ended (diverged, or completed to ``steps``): ``{status, steps_done,
    message, wall_time_s}``."""
    summary = out / "summary.json"
    if summary.exists():
        done = json.loads(summary.read_text())
        if done["status"] == "diverged" or done["steps_done"] >= steps:
            return _row(done)
    done = subprocess.run(command(flags, seed, steps, out), check=False)
    if not summary.exists():  # it never started (a usage error): say so in the row
        return {"status": "error", "steps_done": 0, "message": f"exit {done.returncode}"}
    return _row(json.loads(summary.read_text()))


def _row(summary: dict) -> dict:
    keys = ("status", "steps_done", "message", "wall_time_s")
    return {k: summary.get(k) for k in keys}


def screen(out: Path, jobs: int = 2) -> list[dict]:
    """Every candidate on every seed to :data:`SCREEN_STEPS`; writes and returns the rows
    ``{candidate, seed, status, steps_done, message, wall_time_s}`` and the pick."""
    tasks = [(name, flags, seed) for name, flags, _ in CANDIDATES for seed in SEEDS]
    with ThreadPoolExecutor(jobs) as pool:
        rows = list(
            pool.map(
                lambda t: {
                    "candidate": t[0],
                    "seed": t[2],
                    **run_one(STABILISED + t[1], t[2], SCREEN_STEPS, out / f"{t[0]}-seed{t[2]}"),
                },
                tasks,
            )
        )
    result = {"rule": RULE, "rows": rows, "pick": pick(rows)}
    (out / "screen.json").write_text(json.dumps(result, indent=1) + "\n")
    return rows


def pick(rows: list[dict]) -> str | None:
    """:data:`RULE` applied to the screen's rows: the first candidate whose every seed
    completed :data:`SCREEN_STEPS` steps, or None."""
    for name, _, _ in CANDIDATES:
        mine = [r for r in rows if r["candidate"] == name]
        if len(mine) == len(SEEDS) and all(
            r["status"] == "completed" and r["steps_done"] >= SCREEN_STEPS for r in mine
        ):
            return name
    return None


def long_runs(out: Path, jobs: int = 1) -> list[dict]:
    """The ``lasting`` variant to :data:`LONG_STEPS` on every seed (resumable)."""
    flags = ("--variant", "lasting")
    with ThreadPoolExecutor(jobs) as pool:
        rows = list(
            pool.map(
                lambda s: {"seed": s, **run_one(flags, s, LONG_STEPS, out / f"lasting-seed{s}")},
                SEEDS,
            )
        )
    (out / "long.json").write_text(json.dumps({"rows": rows}, indent=1) + "\n")
    return rows


def main(argv: list[str]) -> int:
    """``screen OUT [JOBS]`` or ``long OUT [JOBS]``; prints the rows."""
    if len(argv) not in (2, 3) or argv[0] not in ("screen", "long"):
        print("usage: python -m bridge.experiments.lasting screen|long OUT [JOBS]", file=sys.stderr)
        return 2
    out, jobs = Path(argv[1]), int(argv[2]) if len(argv) == 3 else (2 if argv[0] == "screen" else 1)
    out.mkdir(parents=True, exist_ok=True)
    rows = screen(out, jobs) if argv[0] == "screen" else long_runs(out, jobs)
    for r in rows:
        print(json.dumps(r))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
