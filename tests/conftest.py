import contextlib
import glob
import importlib.util
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from bridge.core.config import ModelConfig
from bridge.model.learner import StepInput
from bridge.model.network import init_parameters


def pytest_collection_modifyitems(config, items):
    """Tests marked ``pedestrians`` need JuPedSim, bridge's extra: skipped without it."""
    if importlib.util.find_spec("jupedsim") is None:
        skip = pytest.mark.skip(reason="needs JuPedSim: pip install -e '.[pedestrians]'")
        for item in items:
            if "pedestrians" in item.keywords:
                item.add_marker(skip)


def random_input(n=6, k=0, seed=0, spread=600.0, dtype=torch.float64, same_heading=False):
    """A random snapshot of n learners (and k sensed bodies) near each other."""
    rng = np.random.default_rng(seed)
    W, b = init_parameters(rng, n)
    v = rng.normal(0, 0.4, (n, 2))
    heading = v / np.linalg.norm(v, axis=1, keepdims=True)
    t = lambda a: torch.tensor(a, dtype=dtype)  # noqa: E731
    return StepInput(
        W=t(W),
        b=t(b),
        h=t(np.abs(rng.normal(0, 0.3, (n, 24)))),
        r=t(rng.uniform(0, spread, (n, 2))),
        v=t(v),
        heading=t(heading),
        dest=t(rng.uniform(-2000, 2000, (n, 2))),
        sensed_r=t(rng.uniform(0, spread, (k, 2))),
        sensed_v=t(rng.normal(0, 0.4, (k, 2))),
    )


@pytest.fixture
def snapshot():
    return random_input()


@pytest.fixture
def cfg():
    return ModelConfig()


@pytest.fixture(scope="session")
def ray_local():
    """One small local Ray (2 CPUs) for every test that runs trials; the sweep engine
    joins it instead of starting its own."""
    import logging

    import ray

    ray.init(
        address="local",
        num_cpus=2,
        include_dashboard=False,
        log_to_driver=False,
        logging_level=logging.WARNING,
        object_store_memory=200 * 1024**2,
    )
    yield ray
    ray.shutdown()


@pytest.fixture
def spec_file(tmp_path):
    """Writes a sweep spec's text to a file in tmp_path; its path."""

    def write(text: str, name: str = "spec.toml"):
        p = tmp_path / name
        p.write_text(text)
        return p

    return write


def imported_by_default_runs(tmp_path, modules, before: str = "") -> list[bool]:
    """Which of ``modules`` a fresh process has imported after a 5-step standalone run
    and a 5-step SUMO run of the main scenario (default flags, ``--quiet``), with the
    statement ``before`` run first."""
    from pathlib import Path

    cfg = Path(__file__).parents[1] / "scenarios" / "polygon.sumocfg"
    k, sumo = str(tmp_path / "k"), str(tmp_path / "s")
    code = (
        f"import sys\n{before}\nfrom bridge.cli import main\n"
        f"main(['kinematic', '--steps', '5', '--quiet', '--out', {k!r}])\n"
        f"main(['run', {str(cfg)!r}, '--steps', '5', '--quiet', '--out', {sumo!r}])\n"
        f"print(*[m in sys.modules for m in {list(modules)!r}])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return [w == "True" for w in out.stdout.strip().splitlines()[-1].split()]


def kill_after_finished(argv: list[str], out, finished: int = 2) -> dict:
    """Run ``python -m bridge *argv`` in a session of its own and SIGKILL the driver and
    its local Ray together once ``finished`` trial folders under ``out`` hold a summary.

    Returns:
        the finished trials' ``summary.json`` paths and their modification times.
    """
    proc = subprocess.Popen(
        [sys.executable, "-m", "bridge", *argv],
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        t0 = time.time()
        while time.time() - t0 < 240 and proc.poll() is None:
            if len(glob.glob(str(out / "*" / "summary.json"))) >= finished:
                break
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGKILL)  # the driver and its local Ray, at once
        proc.wait()
    finally:
        for pid in _session_processes(proc.pid):  # a Ray worker that outlived its raylet
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
    return {p: os.stat(p).st_mtime_ns for p in glob.glob(str(out / "*" / "summary.json"))}


def _session_processes(sid: int) -> list[int]:
    ps = subprocess.run(["ps", "-eo", "pid=,sid="], capture_output=True, text=True).stdout
    return [int(p) for p, s in (line.split() for line in ps.splitlines()) if int(s) == sid]
