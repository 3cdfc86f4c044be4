"""The two backends on one world: ``bridge run`` of the polygon scenario cut to N cars
against ``bridge kinematic --n N`` (the same seed draws the same spawns, destinations and
networks), step by step; the README's *Equivalence of the two backends* table.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from bridge.experiments.bench import sumo_scenario

STEPS = 2000
CARS = (10, 50)
COLUMNS = ["x", "y", "vx", "vy"]


def relative_error(a: pd.DataFrame, b: pd.DataFrame) -> np.ndarray:
    """Per step of two traces merged on ``step, id``: the largest |a - b| / max(|b|, 1)
    over x, y, vx, vy and the cars (1 = v_max for the velocities): ``[steps]``."""
    m = a.merge(b, on=["step", "id"], suffixes=("_a", "_b"))
    xa = m[[f"{c}_a" for c in COLUMNS]].to_numpy()
    xb = m[[f"{c}_b" for c in COLUMNS]].to_numpy()
    d = (np.abs(xa - xb) / np.maximum(np.abs(xb), 1.0)).max(1)
    return pd.Series(d).groupby(m["step"].to_numpy()).max().to_numpy()


def _first_above(err: np.ndarray, level: float) -> str:
    above = np.flatnonzero(err > level)
    return str(int(above[0])) if len(above) else "never"


def _run(argv: list[str]) -> dict:
    subprocess.run([sys.executable, "-m", "bridge", *argv, "--quiet"], check=True)
    return json.loads((Path(argv[argv.index("--out") + 1]) / "summary.json").read_text())


def equivalence_table(outs=(), cars=CARS, steps: int = STEPS) -> str:
    """For each N of ``cars``: the first steps at which the two backends' traces differ by
    more than 10⁻⁹ and 10⁻⁶, the largest difference, and both runs' arrivals and
    collision events (``outs`` unused: the runs live in a temporary folder)."""
    lines = [
        "| cars | at step 0 | first step above 10⁻⁹ | first step above 10⁻⁶ "
        f"| max over {steps} steps | arrivals, SUMO / standalone | collision events |",
        "|---:|---:|---:|---:|---:|---|---|",
    ]
    for n in cars:
        with tempfile.TemporaryDirectory() as tmp:
            cfg = sumo_scenario(n, Path(tmp), side_m=100.0)
            a, b = Path(tmp) / "sumo", Path(tmp) / "kinematic"
            sa = _run(["run", str(cfg), "--steps", str(steps), "--out", str(a)])
            sb = _run(["kinematic", "--n", str(n), "--steps", str(steps), "--out", str(b)])
            err = relative_error(
                pd.read_parquet(a / "trace.parquet"), pd.read_parquet(b / "trace.parquet")
            )
        ma, mb = sa["metrics"], sb["metrics"]
        lines.append(
            f"| {n} | {err[0]:.1e} | {_first_above(err, 1e-9)} | {_first_above(err, 1e-6)} "
            f"| {err.max():.2g} | {ma['arrivals']} / {mb['arrivals']} "
            f"| {ma['collision_events']} / {mb['collision_events']} |"
        )
    return "\n".join(lines) + "\n"


def substep_error(n: int, substeps: int, steps: int, folder: Path) -> np.ndarray:
    """Per model step, the relative error (:func:`relative_error`) between ``bridge run``
    of the polygon cut to ``n`` cars with ``substeps`` model steps per SUMO step for
    ``steps`` SUMO steps, and the standalone world of the same layout for ``substeps x
    steps`` steps (``bridge kinematic --scenario`` of the same file): ``[substeps x steps]``."""
    cfg = sumo_scenario(n, folder, side_m=100.0)
    sets = ["--set", f"substeps={substeps}", "--set", "trace_substeps=on"]
    a, b = folder / f"sumo-{substeps}", folder / f"kinematic-{substeps}"
    _run(["run", str(cfg), "--steps", str(steps), "--out", str(a), *sets])
    _run(["kinematic", "--scenario", str(cfg), "--steps", str(steps), "--out", str(b), *sets])
    return relative_error(
        pd.read_parquet(a / "trace.parquet"), pd.read_parquet(b / "trace.parquet")
    )


def substeps_table(outs=(), cars: int = 10, substeps=(1, 3, 10), steps: int = 200) -> str:
    """For each K of ``substeps``: ``bridge run`` with K model steps per SUMO step against
    the standalone world of K x the steps on the same layout (:func:`substep_error`;
    ``outs`` unused: the runs live in a temporary folder)."""
    lines = [
        f"| K | model steps | first step above 10⁻⁹ | max over {steps} SUMO steps ({cars} cars) |",
        "|---:|---:|---:|---:|",
    ]
    for k in substeps:
        with tempfile.TemporaryDirectory() as tmp:
            err = substep_error(cars, k, steps, Path(tmp))
        lines.append(f"| {k} | {len(err)} | {_first_above(err, 1e-9)} | {err.max():.2g} |")
    return "\n".join(lines) + "\n"
