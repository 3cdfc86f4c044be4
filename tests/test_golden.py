"""Golden digests: the numeric outputs of short runs of both backends, bit for bit.

Each case runs the command line in this process and hashes every numeric column of
``trace.parquet``, ``fcd.parquet`` and ``loss.parquet`` (their bytes, in column order), the
numeric arrays of the last checkpoint (W, b, h, state) and the numeric metrics of
``summary.json``. The digests in ``golden.json`` were made before
the package was split into subpackages; a refactor must leave them unchanged. A change
that is meant to move outputs regenerates them deliberately:

    BRIDGE_GOLDEN=update python -m pytest tests/test_golden.py

The bits hold on every x86-64 CPU with AVX2 and FMA (x86-64-v3): the kernels are compiled for
that CPU whatever the host's (bridge.core.jit.target) and transcendental functions are
libm's (bridge.core.libm). An AVX-512 host is checked also as an AVX2 one would run it.
"""

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from bridge.cli import main

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = Path(__file__).with_name("golden.json")
SCENARIOS = ROOT / "scenarios"

#: name -> command line (the output folder is appended)
CASES = {
    "kinematic": "kinematic --n 20 --size 2000 --steps 150".split(),
    "kinematic-seed3-trace-every": (
        "kinematic --seed 3 --n 12 --size 1500 --steps 120 --trace-every 7".split()
    ),
    "stabilised": "kinematic --variant stabilised --n 20 --size 2000 --steps 150".split(),
    "study-options": (
        "kinematic --n 16 --size 1500 --steps 100 --speed-floor 0.1 --extent 120 "
        "--grad-steps 2".split()
    ),
    "recurrence-sync-order0": (
        "kinematic --n 10 --size 1200 --steps 100 --recurrence sync --order 0 --inputs log1p "
        "--grad-clip 1".split()
    ),
    "cutoff": "kinematic --n 60 --size 3000 --steps 100 --cutoff 800".split(),
    "orca-evaluate": "kinematic --policy orca --n 20 --size 2000 --steps 150 --evaluate".split(),
    "straight": "kinematic --policy straight --n 20 --size 2000 --steps 100".split(),
    "preset-head-on": "kinematic --preset head-on --steps 200".split(),
    "kinematic-scenario": ["kinematic", "--scenario", str(SCENARIOS / "crossing.sumocfg"),
                           "--steps", "100"],
    "sumo-polygon": ["run", str(SCENARIOS / "polygon.sumocfg"), "--steps", "80"],
    "sumo-mixed": ["run", str(SCENARIOS / "mixed.sumocfg"), "--steps", "80", "--evaluate"],
}  # fmt: skip

#: summary metrics that measure the machine, not the run
_TIMINGS = ("wall", "steps_per_s", "time", "elapsed")


def _arrays_digest(named) -> str:
    """The digest of the numeric arrays among ``(name, array)`` pairs, names included."""
    h = hashlib.sha256()
    for name, a in named:
        if a.dtype.kind in "fiub":
            h.update(name.encode())
            h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


def _numeric_digest(table) -> str:
    columns = table.column_names
    return _arrays_digest((n, table.column(n).to_numpy(zero_copy_only=False)) for n in columns)


def _metrics_digest(summary: dict) -> str:
    flat = {}

    def walk(prefix, value):
        if isinstance(value, dict):
            for k, v in value.items():
                walk(f"{prefix}.{k}" if prefix else k, v)
        elif isinstance(value, bool | int | float) and not any(t in prefix for t in _TIMINGS):
            flat[prefix] = float(value)

    walk("", summary.get("metrics", {}))
    return hashlib.sha256(json.dumps(flat, sort_keys=True).encode()).hexdigest()[:16]


def digests(out: Path) -> dict:
    """The digests of one run folder: one per output table, one of the summary metrics."""
    found = {}
    for name in ("trace", "fcd", "loss"):
        path = out / f"{name}.parquet"
        if path.exists():
            found[name] = _numeric_digest(pq.read_table(path))
    checkpoints = sorted(out.glob("checkpoint-*.npz"), key=lambda p: int(p.stem.split("-")[1]))
    if checkpoints:
        with np.load(checkpoints[-1]) as saved:
            found["checkpoint"] = _arrays_digest((k, saved[k]) for k in sorted(saved.files))
    summary = json.loads((out / "summary.json").read_text())
    found["status"] = summary["status"]
    found["metrics"] = _metrics_digest(summary)
    return found


@pytest.fixture(scope="module")
def golden():
    if os.environ.get("BRIDGE_GOLDEN") == "update":
        return None
    return json.loads(GOLDEN.read_text())


@pytest.mark.parametrize("case", list(CASES))
def test_outputs_match_the_golden_digests(case, golden, tmp_path):
    out = tmp_path / case
    assert main([*CASES[case], "--quiet", "--out", str(out)]) == 0
    got = digests(out)
    if golden is None:
        stored = json.loads(GOLDEN.read_text()) if GOLDEN.exists() else {}
        stored[case] = got
        GOLDEN.write_text(json.dumps(dict(sorted(stored.items())), indent=1) + "\n")
        pytest.skip("golden digests written")
    assert got == golden[case]


def test_the_digest_sees_one_ulp(tmp_path):
    """A digest changes when one number of one column moves by one ulp."""
    import pyarrow as pa

    x = np.linspace(0.0, 1.0, 50)
    a = pa.table({"x": x, "id": np.arange(50)})
    y = x.copy()
    y[17] = np.nextafter(y[17], 2.0)
    b = pa.table({"x": y, "id": np.arange(50)})
    assert _numeric_digest(a) != _numeric_digest(b)
    assert _numeric_digest(a) == _numeric_digest(pa.table({"x": x.copy(), "id": np.arange(50)}))


#: what an AVX2-only x86-64-v3 machine's libraries do, made to happen on an AVX-512 one:
#: numpy's, glibc's, OpenBLAS's and torch's run-time dispatch told to skip AVX-512 (numba
#: needs no telling: bridge fixes its target)
AVX2_MACHINE = {
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
    "GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX512F,-AVX512DQ,-AVX512BW,-AVX512VL,-AVX512CD",
    "OPENBLAS_CORETYPE": "Haswell",
    "ATEN_CPU_CAPABILITY": "avx2",
}


@pytest.mark.skipif(os.environ.get("BRIDGE_GOLDEN") == "update", reason="writing digests")
def test_an_avx2_machine_gives_the_same_digests():
    """The golden cases (those of the kinematic world, its cut-off, a baseline and SUMO)
    give the same digests with the AVX-512 paths of every library turned off: the bits do
    not follow the CPU's vector width (before bridge fixed its kernels' target and took
    atan2 and exp from libm, every case but the SUMO ones differed here)."""
    env = {k: v for k, v in os.environ.items() if k != "BRIDGE_GOLDEN"} | AVX2_MACHINE
    cases = ("kinematic", "stabilised", "cutoff", "orca-evaluate", "sumo-mixed")
    ids = [f"{__file__}::test_outputs_match_the_golden_digests[{c}]" for c in cases]
    done = subprocess.run(
        [sys.executable, "-m", "pytest", *ids, "-o", "addopts=", "-p", "no:cacheprovider"],
        env=env, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout[-3000:]
    assert f"{len(cases)} passed" in done.stdout, done.stdout[-3000:]
