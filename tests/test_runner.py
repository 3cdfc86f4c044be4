"""Checkpoint rotation (--keep-checkpoints) and resuming after it."""

import numpy as np
import pyarrow.parquet as pq

from bridge.cli import main

SMALL = ["kinematic", "--n", "6", "--size", "1200", "--seed", "4", "--quiet"]


def checkpoints(out) -> list[int]:
    return sorted(int(p.stem.split("-")[1]) for p in out.glob("checkpoint-*.npz"))


def test_rotation_keeps_the_newest_and_resume_after_it_is_exact(tmp_path):
    full, part = tmp_path / "full", tmp_path / "part"
    assert main([*SMALL, "--steps", "70", "--out", str(full)]) == 0
    assert main([*SMALL, "--steps", "50", "--checkpoint-every", "10", "--keep-checkpoints",
                 "2", "--out", str(part)]) == 0  # fmt: skip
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
    assert main([*SMALL, "--steps", "50", "--checkpoint-every", "10", "--keep-checkpoints",
                 "0", "--out", str(b)]) == 0  # fmt: skip
    assert checkpoints(b) == [10, 20, 30, 40, 50]


def test_rotation_leaves_later_checkpoints_of_the_folder_alone(tmp_path):
    out = tmp_path / "o"
    assert main([*SMALL, "--steps", "40", "--checkpoint-every", "10", "--keep-checkpoints",
                 "0", "--out", str(out)]) == 0  # fmt: skip
    # resumed from step 10 and ended at 20: 30 and 40 are of the earlier run, newer steps
    assert main(["kinematic", "--resume", str(out / "checkpoint-10.npz"), "--steps", "20",
                 "--keep-checkpoints", "1", "--quiet"]) == 0  # fmt: skip
    assert checkpoints(out) == [20, 30, 40]


def test_a_fresh_copy_will_compile_and_says_so(tmp_path):
    """A copy of the package has no numba cache beside it: the line is due; here, where
    kernels ran, it is not."""
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    import bridge
    from bridge.config import RunConfig
    from bridge.runner import will_compile

    src = Path(bridge.__file__).parent
    shutil.copytree(src, tmp_path / "bridge", ignore=shutil.ignore_patterns("__pycache__"))
    probe = (
        "import bridge; from bridge.config import RunConfig; "
        "from bridge.runner import will_compile; "
        f"assert bridge.__file__.startswith({str(tmp_path)!r}); print(will_compile(RunConfig()))"
    )
    p = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                       cwd=tmp_path, env={"PYTHONPATH": str(tmp_path)}, timeout=120)  # fmt: skip
    assert p.stdout.strip() == "True", p.stderr[-800:]
    assert main([*SMALL, "--steps", "2", "--out", str(tmp_path / "warm")]) == 0
    assert will_compile(RunConfig()) is False
