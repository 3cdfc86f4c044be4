"""``bridge reproduce --docs``: the READMEs' generated tables, measured again and written back.

A generated block in ``README.md`` or ``scenarios/README.md`` sits between two markers,

    <!-- docs:NAME -->
    ...
    <!-- /docs:NAME -->

and :data:`BLOCKS` says how it is made: the ``bridge`` command lines it runs (each given
``--out runs/docs/NAME/<k>``, so a rerun reuses the runs that finished) and how its
markdown is cut from their ``table.md``. The block starts with a stamp: the command, the
commit, the date, the CPU and the kernels' target (:func:`bridge.core.jit.target`), the
wall time. Since the kernels' bits do not depend on the CPU (x86-64-v3), every such
machine writes the same tables; only the stamp differs.
"""

from __future__ import annotations

import importlib
import json
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from bridge.core import jit
from bridge.core.errors import ConfigError
from bridge.experiments.provenance import cpu_name, git_commit
from bridge.sim.recording import atomic_write_bytes

ROOT = Path(__file__).resolve().parents[2]
#: the files that hold generated blocks, relative to the checkout
FILES = ("README.md", "scenarios/README.md")
_BLOCK = re.compile(
    r"(<!-- docs:(?P<name>[\w-]+) -->\n)(?P<body>.*?)(<!-- /docs:(?P=name) -->)", re.S
)


@dataclass(frozen=True)
class Block:
    """One generated block.

    Attributes:
        file: the README holding it (one of :data:`FILES`).
        commands: ``bridge`` command lines (without ``python -m bridge`` and ``--out``).
        heading: the level given to ``table.md``'s ``### scenario`` headings (``####``).
        runs: the commands are single runs (``bridge run``, ``bridge kinematic``): the
            block is one table, a row of :data:`RUN_COLUMNS` per command (a diverged run
            is a row, not a failure); else each command writes a ``table.md``, or, for
            ``bridge analyse`` (given ``{k}``: the k-th command's output folder), the block
            is what it prints.
        render: ``"module:function"`` that makes the block's tables instead, given the
            commands' output folders (``[Path]``; they may be none).
        folder: another block whose run folders these commands share (its runs reused).
    """

    file: str
    commands: tuple[str, ...]
    heading: str = "####"
    runs: bool = False
    render: str | None = None
    folder: str | None = None


_POLICIES = "learned,stabilised,orca,social-force,collision-free-speed,anticipation-velocity"
_WALLS = (
    "compare --policies routed,walled,learned,stabilised,orca,social-force,"
    "collision-free-speed,anticipation-velocity,straight --scenarios doorway,l-square,pillars"
)
BLOCKS: dict[str, Block] = {
    "reproduce-full-grid": Block(
        "scenarios/README.md", ("reproduce --full-grid --seeds 5 --steps 10000 --jobs 2",)
    ),
    "compare-default": Block("scenarios/README.md", ("compare",)),
    "compare-cross": Block(
        "scenarios/README.md", (f"compare --policies {_POLICIES},straight --scenarios cross-2x5",)
    ),
    "scenarios": Block(
        "scenarios/README.md",
        (
            "run scenarios/polygon.sumocfg",
            "run scenarios/polygon.sumocfg --steps 10000",
            "run scenarios/crossing.sumocfg",
            "run scenarios/crossing.sumocfg --set inputs=log1p --set grad_clip=1 "
            "--set lambda1=3e7 --set lambda2=3e7",
            "run scenarios/plaza.sumocfg",
        ),
        runs=True,
    ),
    "one-run": Block(
        "scenarios/README.md", ("kinematic --steps 10000 --seed 0", "analyse {0}"), runs=True
    ),
    "presets": Block("scenarios/README.md", (), render="bridge.experiments.presets:outcomes_table"),
    "study-rule": Block(
        "scenarios/README.md",
        ("sweep scenarios/sweeps/study-rule.toml",),
        render="bridge.experiments.study:rule_table",
    ),
    "study-tau": Block(
        "scenarios/README.md",
        ("sweep scenarios/sweeps/study-tau.toml",),
        render="bridge.experiments.study:tau_table",
    ),
    "study-search": Block(
        "scenarios/README.md",
        ("sweep scenarios/sweeps/study-safe.toml", "sweep scenarios/sweeps/study-safe-2.toml"),
        render="bridge.experiments.study:search_summary",
    ),
    "equivalence": Block(
        "scenarios/README.md", (), render="bridge.experiments.equivalence:equivalence_table"
    ),
    "equivalence-substeps": Block(
        "scenarios/README.md", (), render="bridge.experiments.equivalence:substeps_table"
    ),
    "study-tau-speed": Block(
        "scenarios/README.md", ("sweep scenarios/sweeps/study-tau-speed.toml",)
    ),
    "study-safe-timing": Block(
        "scenarios/README.md",
        ("sweep scenarios/sweeps/study-safe-timing.toml",),
        render="bridge.experiments.study:timing_table",
    ),
    "compare-anticipation": Block(
        "scenarios/README.md",
        (
            "compare --policies anticipation-velocity --scenarios "
            "head-on,three-way,circle-12,circle-24 --seeds 1",
        ),
    ),
    "study-encounters": Block(
        "scenarios/README.md",
        (
            "compare --policies learned,stabilised,safe,orca --scenarios "
            "head-on,three-way,circle-12,circle-24 --seeds 5",
        ),
    ),
    "study-spawn-diagonal": Block(
        "scenarios/README.md", ("sweep scenarios/sweeps/study-spawn-diagonal.toml",)
    ),
    "study-polygon-rule": Block(
        "scenarios/README.md",
        (
            "compare --policies learned,stabilised,safe,orca,social-force --scenarios polygon "
            "--seeds 10 --steps 10000",
        ),
        render="bridge.experiments.study:polygon_rule_table",
        folder="study-polygon",
    ),
    "compare-walls": Block("scenarios/README.md", (_WALLS,)),
    "walls-figure": Block(
        "scenarios/README.md",
        (_WALLS,),
        render="bridge.experiments.study_walls:walls_figure",
        folder="compare-walls",
    ),
    "walls-search": Block(
        "scenarios/README.md", (), render="bridge.experiments.study_walls:search_table"
    ),
    "walls-search-3": Block(
        "scenarios/README.md", (), render="bridge.experiments.study_walls_3:search_table"
    ),
    "walls-search-4": Block(
        "scenarios/README.md", (), render="bridge.experiments.study_walls_4:search_table"
    ),
    "buildings-persons": Block(
        "scenarios/README.md",
        tuple(
            f"run scenarios/buildings.sumocfg --steps 600 --seed {seed} "
            f"--set lambda1=20 --set lambda2=20{kind}"
            for seed in (0, 1, 2)
            for kind in ("", " --set person_lambda1=160 --set person_lambda2=160")
        ),
        runs=True,
    ),
    "study-polygon": Block(
        "scenarios/README.md",
        (
            "compare --policies learned,stabilised,safe,orca,social-force --scenarios polygon "
            "--seeds 10 --steps 10000",
        ),
    ),
}


#: a run's row: (column, summary.json metric, format)
RUN_COLUMNS = (
    ("τ [steps]", "tau", "{:.1f}"),
    ("plateau H̄", "loss_plateau", "{:.3f}"),
    ("arrivals", "arrivals", "{:.0f}"),
    ("share arrived", "share_arrived", "{:.2f}"),
    ("collision events / 1000 car-steps", "collision_events_per_1000", "{:.3f}"),
    ("with SUMO vehicles", "vehicle_collision_events", "{:.0f}"),
    ("with persons", "person_collision_events", "{:.0f}"),
    ("min centre distance", "min_centre_distance", "{:.1f}"),
)


def run_row(command: str, summary: dict) -> str:
    """One run's row: its command, status (a divergence's step), :data:`RUN_COLUMNS`."""
    m = summary.get("metrics", {})
    status = summary["status"]
    if status == "diverged":
        step = re.search(r"step (\d+)", summary.get("message", ""))
        status = f"diverged at step {step[1]}" if step else status
    cells = []
    for _, key, f in RUN_COLUMNS:
        v = m.get(key)
        cells.append("n/a" if v is None or v != v else f.format(v))  # (NaN: no fit, ...)
    return f"| `{command}` | {status} | " + " | ".join(cells) + " |"


def runs_table(commands, summaries) -> str:
    """The table of single runs, one :func:`run_row` each."""
    head = ["command", "status"] + [c for c, _, _ in RUN_COLUMNS]
    lines = ["| " + " | ".join(head) + " |", "|---|---|" + "---:|" * len(RUN_COLUMNS)]
    lines += [run_row(c, s) for c, s in zip(commands, summaries, strict=True)]
    return "\n".join(lines) + "\n"


def printed(text: str) -> str:
    """What ``bridge analyse`` printed, as a text block (its lines naming paths left out)."""
    keep = [ln for ln in text.splitlines() if not ln.startswith(("metrics of ", "wrote "))]
    return "```text\n" + "\n".join(keep).strip("\n") + "\n```\n"


def tables(text: str, heading: str = "####") -> str:
    """The tables of a ``table.md`` (``compare``'s or ``reproduce``'s), with the headings
    and the lines listing failed runs between them; provenance and prose left out.

    Args:
        text: the file's text. heading: what its ``###`` headings become.
    """
    keep = []
    for line in text.splitlines():
        if line.startswith("### "):
            keep += [heading + line[3:], ""]
        elif line.startswith(("|", "- ")):
            keep.append(line)
        elif not line.strip() and keep and keep[-1]:
            keep.append("")
    return "\n".join(keep).strip() + "\n"


def stamp(name: str, block: Block, runs: int, seconds: float) -> str:
    """The block's first line: how to make it again, where and when it was made, and what
    its runs cost (their own wall times, kept when a rerun reuses them).

    Args:
        runs: how many runs the commands made; seconds: their summed wall time.
    """
    cmds = "; ".join(f"`python -m bridge {c}`" for c in block.commands) or f"`{block.render}`"
    date = datetime.now(UTC).strftime("%Y-%m-%d")
    commit = git_commit(ROOT, ignore=FILES)  # (the blocks being written are no change)
    minutes, rest = divmod(round(seconds), 60)
    return (
        f"*Generated by `python -m bridge reproduce --docs --only {name}` ({cmds}) at commit "
        f"{commit}, {date}, on {cpu_name()} (kernels for {jit.target()[0]})"
        + (f"; {runs} run{'s' * (runs != 1)}, {minutes} min {rest} s of run time" if runs else "")
        + ".*\n"
    )


def _run(name: str, command: str, out: Path, outs: list[Path], single: bool) -> str:
    """Run one of block ``name``'s commands into ``out`` (``{k}`` in it: ``outs[k]``); its
    stdout. A failure is a ConfigError, but for a single run that diverged (a row)."""
    analyse = command.startswith("analyse")
    words = shlex.split(command.format(*outs))
    argv = [sys.executable, "-m", "bridge", *words, *([] if analyse else ["--quiet"])]
    done = subprocess.run([*argv, "--out", str(out)], cwd=ROOT, capture_output=True, text=True)
    diverged = single and _summary(out).get("status") == "diverged"
    if done.returncode != 0 and not diverged:
        tail = (done.stderr or done.stdout).strip().splitlines()[-1:] or ["(no output)"]
        raise ConfigError(f"--docs {name}: `{command}` failed: {tail[0]}")
    return done.stdout


def _summary(out: Path) -> dict:
    """A single run's ``summary.json`` in ``out`` ({} if there is none)."""
    path = out / "summary.json"
    return json.loads(path.read_text()) if path.exists() else {}


def _cost(out: Path) -> tuple[int, float]:
    """How many runs a command's folder holds and their summed wall time (s): a sweep's
    ``results.parquet``, else a single run's ``summary.json``, else none."""
    if (out / "results.parquet").exists():
        wall = pq.read_table(out / "results.parquet", columns=["wall_time_s"]).column(0)
        return len(wall), float(np.nansum(wall.to_numpy(zero_copy_only=False).astype(float)))
    summary = _summary(out)
    return (1, summary["wall_time_s"]) if summary else (0, 0.0)


def make(name: str, runs: Path) -> str:
    """Run block ``name``'s commands into ``runs/name/<k>`` and return its new body."""
    block = BLOCKS[name]
    outs = [runs / (block.folder or name) / str(k) for k in range(len(block.commands))]
    shown = []  # what bridge analyse printed
    for command, out in zip(block.commands, outs, strict=True):
        single = block.runs and not command.startswith("analyse")
        if single and _summary(out):
            continue  # a single run finished before: reused, as sweeps reuse their trials
        stdout = _run(name, command, out, outs, single)
        if command.startswith("analyse"):
            shown.append(printed(stdout))
    costs = [_cost(out) for out in outs]
    count, seconds = sum(c for c, _ in costs), sum(s for _, s in costs)
    if block.render:
        module, _, function = block.render.partition(":")
        parts = [getattr(importlib.import_module(module), function)(outs)]
    elif block.runs:
        singles = [(c, o) for c, o in zip(block.commands, outs, strict=True) if _summary(o)]
        parts = [runs_table([c for c, _ in singles], [_summary(o) for _, o in singles]), *shown]
    else:
        parts = [tables((out / "table.md").read_text(), block.heading) for out in outs]
    return stamp(name, block, count, seconds) + "\n" + "\n".join(parts)


def blocks_in(text: str) -> list[str]:
    """The names of the generated blocks in a README's ``text``, in order."""
    return [m["name"] for m in _BLOCK.finditer(text)]


def replace(text: str, name: str, body: str) -> str:
    """``text`` with block ``name``'s body replaced (ConfigError if it has none)."""
    found = [m for m in _BLOCK.finditer(text) if m["name"] == name]
    if len(found) != 1:
        raise ConfigError(f"--docs: {len(found)} blocks named {name!r} (want exactly one)")
    m = found[0]
    return text[: m.start("body")] + body.rstrip("\n") + "\n" + text[m.end("body") :]


def regenerate(names: list[str], runs: Path, root: Path = ROOT) -> list[str]:
    """Make each named block and write it into its README; the files written.

    Args:
        names: keys of :data:`BLOCKS` (checked before anything runs).
        runs: where the commands' outputs go (reused on a rerun).
        root: the checkout holding :data:`FILES`.
    """
    unknown = [n for n in names if n not in BLOCKS]
    if unknown:
        raise ConfigError(
            f"--docs: unknown block(s) {', '.join(unknown)} (known: {', '.join(BLOCKS)})"
        )
    for n in names:  # a missing marker is found before hours of runs, not after
        replace((root / BLOCKS[n].file).read_text(), n, "")
    written = []
    for n in names:
        body = make(n, runs)
        path = root / BLOCKS[n].file
        atomic_write_bytes(path, replace(path.read_text(), n, body).encode())
        written.append(f"{BLOCKS[n].file}: {n}")
        print(f"--docs: {n} written into {BLOCKS[n].file}", flush=True)
    return written
