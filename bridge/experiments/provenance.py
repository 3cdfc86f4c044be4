"""Where a report comes from: the commit of the code that wrote it, and the CPU."""

from __future__ import annotations

import contextlib
import platform
import subprocess
from pathlib import Path


def git_commit(cwd: Path, ignore: tuple[str, ...] = ()) -> str:
    """The short commit of the git work tree at ``cwd`` (``" (with uncommitted changes)"``
    added when tracked files differ from it, those in ``ignore`` aside), or ``unknown``
    outside git."""
    try:
        git = {"cwd": cwd, "capture_output": True, "text": True}
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], check=True, **git)
        status = ["git", "status", "--porcelain", "--untracked-files=no", "--", "."]
        dirty = subprocess.run(status + [f":(exclude){p}" for p in ignore], **git)
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head.stdout.strip() + (" (with uncommitted changes)" if dirty.stdout.strip() else "")


def cpu_name() -> str:
    """The CPU's model name (Linux's /proc/cpuinfo; else what platform says)."""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()
