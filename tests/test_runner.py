"""Checkpoint rotation (--keep-checkpoints) and resuming after it."""

import json
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

import bridge
import bridge.sim.runner as runner
from bridge.cli import main
from bridge.core import jit as aot
from bridge.core.area import Area
from bridge.core.config import RunConfig, WorldConfig
from bridge.sim.runner import will_compile

SMALL = ["kinematic", "--n", "6", "--size", "1200", "--seed", "4", "--quiet"]


def checkpoints(out) -> list[int]:
    return sorted(int(p.stem.split("-")[1]) for p in out.glob("checkpoint-*.npz"))


def test_rotation_keeps_the_newest_and_resume_after_it_is_exact(tmp_path):
    full, part = tmp_path / "full", tmp_path / "part"
    assert main([*SMALL, "--steps", "70", "--out", str(full)]) == 0
    assert (
        main(
            [
                *SMALL,
                "--steps",
                "50",
                "--checkpoint-every",
                "10",
                "--keep-checkpoints",
                "2",
                "--out",
                str(part),
            ]
        )
        == 0
    )
    assert checkpoints(part) == [40, 50]
    resume = ["kinematic", "--resume", str(part / "checkpoint-40.npz"), "--steps", "70"]
    assert main([*resume, "--checkpoint-every", "10", "--keep-checkpoints", "2", "--quiet"]) == 0
    assert checkpoints(part) == [60, 70]
    assert pq.read_table(full / "trace.parquet").equals(pq.read_table(part / "trace.parquet"))
    a, b = np.load(full / "checkpoint-70.npz"), np.load(part / "checkpoint-70.npz")
    for k in ("W", "b", "h", "r", "v", "heading", "dest", "dest_step"):
        assert np.array_equal(a[k], b[k]), k


def test_default_keeps_three_zero_keeps_all(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert main([*SMALL, "--steps", "50", "--checkpoint-every", "10", "--out", str(a)]) == 0
    assert checkpoints(a) == [30, 40, 50]
    assert (
        main(
            [
                *SMALL,
                "--steps",
                "50",
                "--checkpoint-every",
                "10",
                "--keep-checkpoints",
                "0",
                "--out",
                str(b),
            ]
        )
        == 0
    )
    assert checkpoints(b) == [10, 20, 30, 40, 50]


def test_rotation_leaves_later_checkpoints_of_the_folder_alone(tmp_path):
    out = tmp_path / "o"
    assert (
        main(
            [
                *SMALL,
                "--steps",
                "40",
                "--checkpoint-every",
                "10",
                "--keep-checkpoints",
                "0",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    # a run that crashed after its checkpoint at 40 (no summary), resumed from step 10 and
    # ended at 20: 30 and 40 are of the earlier run, newer steps
    (out / "summary.json").unlink()
    assert (
        main(
            [
                "kinematic",
                "--resume",
                str(out / "checkpoint-10.npz"),
                "--steps",
                "20",
                "--keep-checkpoints",
                "1",
                "--quiet",
            ]
        )
        == 0
    )
    assert checkpoints(out) == [20, 30, 40]


@pytest.mark.parametrize(
    "built",
    [
        False,
        pytest.param(
            True, marks=pytest.mark.skipif(aot.compiled() is None, reason="no ahead-of-time build")
        ),
    ],
)
def test_a_fresh_copy_will_compile_and_says_so(tmp_path, built):
    """A copy of the package has no numba cache beside it: the line is due unless the
    copy has the install's ahead-of-time build (bridge/core/jit.py), and due in any case for
    N = 200, whose threaded step (200² pairs) is never built; here, where kernels ran,
    it is not."""
    src = Path(bridge.__file__).parent
    shutil.copytree(src, tmp_path / "bridge", ignore=shutil.ignore_patterns("__pycache__"))
    probe = (
        ("" if built else "import sys; sys.modules['bridge._aot'] = None; ")  # as if not built
        + "import bridge; from bridge.core.config import RunConfig; "
        "from bridge.core.config import WorldConfig; from bridge.sim.runner import will_compile; "
        f"assert bridge.__file__.startswith({str(tmp_path)!r}); print(will_compile(RunConfig()), "
        "will_compile(RunConfig(world=WorldConfig(n=200))))"
    )
    p = subprocess.run(
        [sys.executable, "-c", probe],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env={"PYTHONPATH": str(tmp_path)},
        timeout=120,
    )
    assert p.stdout.split() == [str(not built), "True"], p.stderr[-800:]
    assert main([*SMALL, "--steps", "2", "--out", str(tmp_path / "warm")]) == 0
    assert will_compile(RunConfig()) is False


def test_checkpoint_size_does_not_grow_with_the_step_count(tmp_path):
    """Two lengths past the tau window: the same N, checkpoints of the same size (the
    per-step history alone took ~340 bytes a step: ~400 kB between these two)."""
    sizes = {}
    for steps in (1100, 2300):
        out = tmp_path / str(steps)
        assert main([*SMALL, "--steps", str(steps), "--trace-every", "100", "--out", str(out)]) == 0
        with np.load(out / f"checkpoint-{steps}.npz") as z:
            sizes[steps] = len(str(z["meta"]))
    assert abs(sizes[2300] - sizes[1100]) < 300, sizes


def test_loss_table_has_every_step_and_resumes_like_the_trace(tmp_path):
    full, part = tmp_path / "full", tmp_path / "part"
    common = [*SMALL, "--trace-every", "7"]
    assert main([*common, "--steps", "60", "--trace-every", "1", "--out", str(full)]) == 0
    assert main([*common, "--steps", "30", "--checkpoint-every", "10", "--out", str(part)]) == 0
    assert (
        main(["kinematic", "--resume", str(part / "checkpoint-20.npz"), "--steps", "60", "--quiet"])
        == 0
    )
    loss = pq.read_table(part / "loss.parquet")
    assert loss.column_names == ["step", "H", "H0", "H1", "H2"]
    assert loss["step"].to_pylist() == list(range(60))  # every step, whatever --trace-every
    assert loss.equals(pq.read_table(full / "loss.parquet"))
    # computed from the full trace: the mean over the cars of each step
    tr = pq.read_table(full / "trace.parquet").to_pandas()
    g = tr.groupby("step")[["H", "H0", "H1", "H2"]].mean()
    got = loss.to_pandas().set_index("step")
    np.testing.assert_allclose(got.to_numpy(), g.to_numpy(), rtol=1e-12, atol=0)
    assert not list(part.glob("*.partial.arrows"))


def test_after_a_crash_the_resumed_loss_table_is_the_unbroken_run_s(tmp_path):
    """A hard crash (no clean-up) after the checkpoint at step 20, rows buffered: the
    resume from it must still find every loss row before step 20 on disk."""
    full, part = tmp_path / "full", tmp_path / "part"
    assert main([*SMALL, "--steps", "40", "--out", str(full)]) == 0
    crash = (
        "import os, sys\n"
        "from bridge.sim import coupling\n"
        "from bridge.cli import main\n"
        "advance = coupling.Coupling.advance\n"
        "def dying(self, limit):\n"  # (steps 20-24 taken, by step() or the lane, then gone)
        "    taken = advance(self, min(limit, 25 - self.step_index))\n"
        "    if self.step_index == 25:\n"
        "        os._exit(9)\n"
        "    return taken\n"
        "coupling.Coupling.advance = dying\n"
        "main(sys.argv[1:])\n"
    )
    p = subprocess.run(
        [
            sys.executable,
            "-c",
            crash,
            *SMALL,
            "--steps",
            "40",
            "--checkpoint-every",
            "10",
            "--out",
            str(part),
        ]
    )
    assert p.returncode == 9 and not (part / "loss.parquet").exists()
    assert (
        main(["kinematic", "--resume", str(part / "checkpoint-20.npz"), "--steps", "40", "--quiet"])
        == 0
    )
    assert pq.read_table(part / "loss.parquet").equals(pq.read_table(full / "loss.parquet"))
    assert pq.read_table(part / "trace.parquet").equals(pq.read_table(full / "trace.parquet"))


@pytest.mark.parametrize("quiet", [False, True])
def test_a_run_that_compiles_says_so_on_stderr_unless_quiet(tmp_path, capsys, monkeypatch, quiet):
    monkeypatch.setattr(runner, "will_compile", lambda config: True)  # as on a fresh copy
    monkeypatch.setattr(aot, "_announced", threading.Event())
    argv = [a for a in SMALL if quiet or a != "--quiet"]
    assert main([*argv, "--steps", "2", "--out", str(tmp_path / "o")]) == 0
    said = capsys.readouterr().err.splitlines().count(aot.COMPILING)
    assert said == (0 if quiet else 1)


def test_a_run_shorter_than_the_plateau_says_why_it_has_no_plateau_loss(tmp_path, capsys):
    """The plateau's mean loss is over steps 1000 to the end (bridge.model.metrics): a
    shorter run has none, and its summary says so, on screen and in summary.json."""
    out = tmp_path / "short"
    assert main([*SMALL[:-1], "--steps", "40", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    row = next(line for line in printed.splitlines() if "plateau (1000-end)" in line)
    assert row.endswith("  n/a (the plateau is steps 1000-end; this run has 40)")
    s = json.loads((out / "summary.json").read_text())
    assert s["metrics"]["loss_plateau"] is None
    assert s["loss_plateau_note"] == "the plateau is steps 1000-end; this run has 40"
    assert s["learners"] == 6 and s["learner_steps"] == 6 * 40  # what the means are over
    row = next(line for line in printed.splitlines() if "learners in the metrics" in line)
    assert row.endswith("  6 (6 at the end, 240 learner-steps)")


def test_a_sumo_run_s_table_gives_metres_seconds_and_sumo_steps_beside_model_units():
    summary_table = runner.summary_table
    metrics = {"min_centre_distance": 260.0, "mean_trip_time": 2500.0, "arrivals": 3}
    run = {"status": "completed", "steps_done": 1500, "metrics": metrics}
    plain = summary_table(run)  # a standalone run: model units only
    assert "  steps  " in plain and "SUMO steps" not in plain and " m)" not in plain
    # 20 m/s x 0.1 s / 100 sub-steps: one unit 0.02 m, one model step 1 ms
    sumo = summary_table({**run, "scale_m": 0.02, "model_step_s": 0.001, "substeps": 100})
    lines = {line.split("  ")[1].strip(): line for line in sumo.splitlines()[1:]}
    assert lines["min centre distance"].endswith("260.0 (5.20 m)")
    assert lines["mean trip time [steps]"].endswith("2500 (2.5 s)")
    assert lines["model steps"].endswith("1500 (15 SUMO steps of 100)")
    one = summary_table({**run, "scale_m": 0.2, "model_step_s": 1.0, "substeps": 1})
    assert "SUMO steps" not in one and "260.0 (52.00 m)" in one


def test_resuming_a_finished_run_in_its_folder_never_cuts_it(tmp_path, capsys):
    """In its own folder a run is continued, never shortened: a total short of the steps
    its summary records, or no step past the checkpoint, is refused and nothing changes;
    a longer total continues it (the earlier steps rewritten bit for bit)."""
    out = tmp_path / "o"
    assert main([*SMALL, "--steps", "30", "--checkpoint-every", "10", "--out", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    for steps, says in (("20", "holds a run to step 30"), ("10", "not past the checkpoint")):
        args = ["kinematic", "--resume", str(out / "checkpoint-10.npz"), "--steps", steps]
        assert main([*args, "--quiet"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and says in err[0], err
        assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    # into another folder the shorter run is fine
    other = ["--steps", "20", "--out", str(tmp_path / "other"), "--quiet"]
    assert main(["kinematic", "--resume", str(out / "checkpoint-10.npz"), *other]) == 0
    trace = pq.read_table(out / "trace.parquet")
    args = ["kinematic", "--resume", str(out / "checkpoint-10.npz"), "--steps", "40", "--quiet"]
    assert main(args) == 0
    assert pq.read_table(out / "trace.parquet").slice(0, len(trace)).equals(trace)


def test_a_walled_run_s_table_says_what_its_walls_were(tmp_path, capsys):
    """`buildings=on` in a city gave wall contacts with no word of how many buildings were
    walls. The table now says it: by hand, a walled square (4 walls), a triangle and a
    square given closed as SUMO writes it (5 points, 4 walls) are 11 segments; the pillars
    preset's row counts what the run's area had (its segments, read independently)."""
    world = {
        "polygon": [[0, 0], [10, 0], [10, 10], [0, 10]],
        "walls": True,
        "obstacles": [[[1, 1], [2, 1], [1, 2]], [[5, 5], [6, 5], [6, 6], [5, 6], [5, 5]]],
    }
    assert runner.walls_said(world) == "the area's boundary and 2 obstacles (11 wall segments)"
    one = {**world, "walls": False, "obstacles": world["obstacles"][:1]}
    assert runner.walls_said(one) == "1 obstacle (3 wall segments)"
    out = tmp_path / "p"
    assert main(["kinematic", "--preset", "pillars", "--steps", "2", "--out", str(out)]) == 0
    row = next(line for line in capsys.readouterr().out.splitlines() if "  walls  " in line)
    s = json.loads((out / "summary.json").read_text())
    w = s["config"]["world"]
    rings = tuple(tuple(map(tuple, r)) for r in w["obstacles"])
    polygon = tuple(map(tuple, w["polygon"]))
    config = WorldConfig(polygon=polygon, obstacles=rings, walls=w["walls"])
    segments = len(Area.of(config).segments)
    assert row.endswith(f"the area's boundary and 9 obstacles ({segments} wall segments)"), row
    assert segments == 4 + 9 * 4
