"""``python -m bridge bench``: step times of every path, with ratios in the same run.

Each case is timed over repeats after a warm-up (so numba compilation is excluded); the
table gives median, min and max per step. The cases of one N are interleaved, a burst
of calls of each per round, so that a machine whose speed drifts (this VM's does, by up
to 1.7x within minutes) slows every case alike and the ratios stay fair. The worlds are the
paper's density (50 cars on a 5000 x 5000 square), scaled in side to N. Timings are
wall-clock on this machine and vary with its load; compare ratios within one run, never
across machines.

The baseline column is the torch reference (:func:`bridge.model.learner.step` with
``kernel="torch"``: chunked all-pairs autograd in float64), kept because every other path
is checked against it; it is slower than a straightforward batched autograd step (the
README gives ~570 steps/s at N = 50 and ~11 at N = 1000 for one), so its ratio is labelled
as a speed-up against the reference, not against autograd as such.

Beyond N = 20 000 only the cut-off paths run (the exact ones are O(N^2)); each N's rows
end with the process's peak resident memory so far (``ru_maxrss``: it includes the
earlier N of the same run, so give the largest N last, or alone, to read its own peak).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import platform
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import torch

from bridge.core import jit, libm
from bridge.core.area import edges
from bridge.core.config import VERSION, ModelConfig, PolicyConfig, RunConfig, WorldConfig
from bridge.core.errors import ConfigError
from bridge.experiments.bench_city import (
    city_rows,
    city_table,
    counted_files,
    counted_rows,
    counted_table,
    file_rows,
)
from bridge.experiments.options import BenchOptions
from bridge.experiments.provenance import cpu_name
from bridge.model.learner import StepInput, step, step_arrays
from bridge.model.neighbours import NeighbourList, pair_bounds
from bridge.policies import registry
from bridge.sim.backend import Bodies, KinematicBackend
from bridge.sim.coupling import Coupling
from bridge.sim.standalone import kinematic_ids, kinematic_world
from bridge.sim.substeps import SubstepBackend
from bridge.sumo.backend import SumoBackend
from bridge.sumo.scenario import load_scenario, resolve

PAPER_DENSITY_SIDE = 5000.0 / np.sqrt(50.0)  # side per sqrt(car)
BENCH_CUTOFF = 1000.0  # per omitted pair: phi1 <= 1e-3 at lambda = 1e6
BASELINE_MAX_N = 2000  # the autograd all-pairs baseline beyond this takes seconds a step
EXACT_MAX_N = 20000  # the compiled exact step beyond this takes seconds a step
BASELINE = "baseline: torch reference autograd step"
TARGET_MAX_N = 2000  # the portable target's cost, measured in child processes up to here


def world_for(n: int, model: ModelConfig, seed: int = 0) -> Coupling:
    side = PAPER_DENSITY_SIDE * np.sqrt(n)
    return kinematic_world(RunConfig(model=model, world=WorldConfig(n=n, size=side), seed=seed))


def drifting_world(n: int, k: int = 78, cars: int = 20) -> Coupling:
    """:func:`world_for`'s world under K = ``k`` sub-steps of its host, beside ``cars``
    scripted cars driving along a road below the square (sensed by every learner, moving
    at their velocity between the host's steps, never touching one): road-speeds' path
    (:class:`~bridge.sim.substeps.SubstepBackend`) without SUMO."""
    side = PAPER_DENSITY_SIDE * np.sqrt(n)
    cfg = RunConfig(world=WorldConfig(n=n, size=side))
    w, eps = cfg.world, cfg.model.eps
    ids = np.array([f"car_{i}" for i in range(cars)], dtype=object)
    r = np.column_stack((np.linspace(0.0, side, cars), np.full(cars, -side / 2)))
    v, h = np.tile([0.8, 0.0], (cars, 1)), np.tile([1.0, 0.0], (cars, 1))
    road = Bodies(ids, r, v, h, np.full(cars, w.car_length), np.full(cars, w.car_width))
    host = KinematicBackend(kinematic_ids(n), w.car_length, w.car_width, k * eps, road)

    def sizes(ids):
        return np.full(len(ids), w.car_length), np.full(len(ids), w.car_width)

    return Coupling(SubstepBackend(host, k, 1.0, eps, sizes), cfg)


@dataclasses.dataclass(frozen=True)
class Case:
    """One timed path: ``fn`` does ``per`` steps (its times are per step); ``repeats``
    caps its calls (slow cases)."""

    name: str
    fn: Callable[[], object]
    repeats: int | None = None
    per: int = 1


def interleaved(cases: list[Case], repeats: int, rounds: int = 10, warmup: int = 2) -> list[dict]:
    """Median, min, max wall time in seconds of each case's calls, the cases interleaved.

    Each of ``rounds`` rounds gives every case one untimed call (its data back in the
    caches, as in a run of steps) and then a burst of timed calls, up to ``repeats`` (or
    the case's own cap) in all.

    Returns:
        one ``{"median", "min", "max", "repeats"}`` per case, in order.
    """
    for c in cases:
        for _ in range(warmup):
            c.fn()
    caps = [repeats if c.repeats is None else c.repeats for c in cases]
    bursts = [-(-cap // rounds) for cap in caps]
    times: list[list[float]] = [[] for _ in cases]
    for _ in range(rounds):
        for c, cap, burst, t in zip(cases, caps, bursts, times, strict=True):
            todo = min(burst, cap - len(t))
            if todo <= 0:
                continue
            c.fn()
            for _ in range(todo):
                t0 = time.perf_counter()
                c.fn()
                t.append((time.perf_counter() - t0) / c.per)
    return [
        {"median": statistics.median(t), "min": min(t), "max": max(t), "repeats": len(t)}
        for t in times
    ]


def snapshot_input(sim: Coupling) -> StepInput:
    """The model's input at the world's current state (numpy)."""
    snap = sim.backend.read()
    pop = sim.population
    k = pop.slots_of(snap.learners.ids)
    lr = snap.learners
    return StepInput(
        W=pop.W[k],
        b=pop.b[k],
        h=pop.h[k],
        r=lr.r,
        v=lr.v,
        heading=lr.heading,
        dest=pop.dest[k],
        sensed_r=np.zeros((0, 2)),
        sensed_v=np.zeros((0, 2)),
    )


def orca_step(s: StepInput) -> Callable[[], None] | None:
    """ORCA's bare step (pyrvo, C++) on the same positions and goals, one pref-velocity
    update + do_step per call: the baseline the loop's speed is measured against, so it
    calls the library itself, not the ``orca`` policy (None if pyrvo is not installed)."""
    try:
        import pyrvo
    except ImportError:
        return None
    sim = pyrvo.RVOSimulator()
    sim.set_time_step(1.0)
    # neighbour distance 15 car-widths, 10 neighbours, horizon 10 steps, radius: half length
    sim.set_agent_defaults(2000.0, 10, 10.0, 10.0, 130.0, 1.0)
    for p in s.r:
        sim.add_agent((float(p[0]), float(p[1])))
    goals = [(float(g[0]), float(g[1])) for g in s.dest]

    def one():
        for i, (gx, gy) in enumerate(goals):
            p = sim.get_agent_position(i)
            dx, dy = gx - p.x, gy - p.y
            d = max((dx * dx + dy * dy) ** 0.5, 1e-9)
            sim.set_agent_pref_velocity(i, (dx / d, dy / d))
        sim.do_step()

    return one


SCENARIO = Path(__file__).resolve().parents[2] / "scenarios"


def sumo_scenario(n: int, folder: Path, side_m: float | None = None) -> Path:
    """The polygon scenario with n learners on a square of side ``side_m`` metres (default:
    the paper's density, 100 m for 50 cars)."""
    side_m = 100.0 * np.sqrt(n / 50.0) if side_m is None else side_m
    add = (SCENARIO / "polygon.add.xml").read_text()
    add = re.sub(
        r'shape="[^"]*"',
        f'shape="0,0 {side_m:g},0 {side_m:g},{side_m:g} 0,{side_m:g}"',
        add,
        count=1,
    )
    (folder / "bench.add.xml").write_text(add)
    cars = "\n".join(
        f'    <vehicle id="{i}" type="autonomous" route="depot" depart="0" '
        'departSpeed="0" departPos="free"/>'
        for i in range(n)
    )
    (folder / "bench.rou.xml").write_text(
        f'<routes>\n    <route id="depot" edges="depot"/>\n{cars}\n</routes>\n'
    )
    cfg = (SCENARIO / "polygon.sumocfg").read_text()
    cfg = cfg.replace("../nets/polygon.net.xml", str(SCENARIO.parent / "nets/polygon.net.xml"))
    cfg = cfg.replace("polygon.rou.xml", "bench.rou.xml").replace(
        "polygon.add.xml", "bench.add.xml"
    )
    path = folder / "bench.sumocfg"
    path.write_text(cfg)
    return path


def sumo_cases(n: int, stack: contextlib.ExitStack) -> list[Case]:
    """The SUMO-coupled step and a bare libsumo move-and-step of the same cars (one
    embedded SUMO serves both: libsumo runs one simulation per process)."""
    tmp = Path(stack.enter_context(tempfile.TemporaryDirectory()))
    run = resolve(load_scenario(sumo_scenario(n, tmp)), [])
    backend = SumoBackend(run, out=None)
    stack.callback(backend.close)
    coupling = Coupling(backend, run.config)
    return [
        Case("SUMO-coupled step (bridge run, no outputs; a record a step)", coupling.step),
        Case(
            f"{SUMO_LOOP} (bridge run, no outputs; {RUN_STEPS} steps a call, per step)",
            lambda: coupling.run(RUN_STEPS),
            per=RUN_STEPS,
        ),
        Case("bare libsumo move-and-step loop", backend.bare_step),
    ]


def policy_cases(n: int) -> list[Case | tuple[str, str]]:
    """The whole loop step (with metrics, no trace) driven by each baseline policy, on the
    same world as the learned model's full loop step."""
    out: list[Case | tuple[str, str]] = []
    for name in registry.POLICIES:
        if name == "learned":
            continue
        label = f"full loop step, policy {name}"
        side = PAPER_DENSITY_SIDE * np.sqrt(n)
        cfg = RunConfig(world=WorldConfig(n=n, size=side), policy=PolicyConfig(name))
        try:
            sim = kinematic_world(cfg)
            sim.step()
        except ConfigError as e:  # its library is missing
            out.append((label, str(e)))
            continue
        out.append(Case(label, sim.step))
    return out


KIND_CASE = "fast exact, a person kind given"
#: the whole loop as a run takes it (Coupling.run: the fast lane where it is open)
LOOP = "full loop, Coupling.run"
SUMO_LOOP = "SUMO-coupled, Coupling.run"
#: sub-steps beside bodies moving between the host's steps (road-speeds' path)
DRIFT_STEP = "sub-steps beside 20 drifting cars, step()"
DRIFT_LOOP = "sub-steps beside 20 drifting cars, Coupling.run"
RUN_STEPS = 20
WALL_CASE = "fast exact, 40 wall segments"


def bench_walls(side: float) -> np.ndarray:
    """40 wall segments ``[40, 4]`` for the square world of ``side``: its boundary and 3 x
    3 square pillars of side / 16 at the quarters (the ``pillars`` world's layout)."""
    h = side / 32.0
    rings = [np.array([(0, 0), (side, 0), (side, side), (0, side)], float)]
    for x in (0.25, 0.5, 0.75):
        for y in (0.25, 0.5, 0.75):
            c = np.array([x * side, y * side])
            rings.append(c + np.array([(-h, -h), (h, -h), (h, h), (-h, h)]))
    return np.concatenate([edges(r) for r in rings])


def cases_for(n: int, repeats: int) -> list[dict]:
    """Every case at N = n, interleaved; each row: name, n, timing (or a note why skipped)."""
    exact = ModelConfig()
    cut = dataclasses.replace(exact, cutoff=BENCH_CUTOFF)
    sim = world_for(n, exact if n <= EXACT_MAX_N else cut)
    for _ in range(3):
        sim.step()  # leave the rest state: moving cars, h != 0
    s = snapshot_input(sim)
    entries: list[Case | tuple[str, str]] = []  # a case, or (name, why it is skipped)
    if n <= BASELINE_MAX_N:
        ts = s.map_arrays(torch.as_tensor)
        ref = dataclasses.replace(exact, kernel="torch")
        entries.append(
            Case(BASELINE, lambda: step(ts, ref), max(3, repeats // 4) if n > 200 else None)
        )
    else:
        entries.append((BASELINE, f"skipped above N = {BASELINE_MAX_N} (seconds per step)"))
    if n <= EXACT_MAX_N:
        entries.append(Case("fast exact: numba kernel", lambda: step_arrays(s, exact)))
    if n <= 2000:  # the kinds path (MODEL.md section 15): a kind given, or walls
        person = dataclasses.replace(exact, person_lambda1=8 * exact.lambda1)
        walled = dataclasses.replace(s, walls=bench_walls(PAPER_DENSITY_SIDE * np.sqrt(n)))
        entries += [
            Case(f"{KIND_CASE}: numba kernel, kinds path", lambda: step_arrays(s, person)),
            Case(f"{WALL_CASE}: numba kernel, kinds path", lambda: step_arrays(walled, exact)),
        ]
    nl = NeighbourList(BENCH_CUTOFF, cut.skin, cut.eps, cut.v_max)
    entries.append(
        Case(f"cut-off {BENCH_CUTOFF:g}: numba + neighbour list", lambda: step_arrays(s, cut, nl))
    )
    kind = "exact" if n <= 2000 else "cut-off"
    full, per = world_for(n, exact if n <= 2000 else cut), RUN_STEPS if n <= 2000 else 1
    whole = world_for(n, exact if n <= 2000 else cut)
    entries += [
        Case(f"full loop step ({kind}, with metrics, no trace; a record a step)", full.step),
        Case(
            f"{LOOP} ({kind}, with metrics, no trace; {per} steps a call, per step)",
            lambda: whole.run(per),
            per=per,
        ),
    ]
    if n <= 2000:
        entries += policy_cases(n)
        one, lane = drifting_world(n), drifting_world(n)
        entries += [
            Case(f"{DRIFT_STEP} (K = 78; a record a step)", one.step),
            Case(f"{DRIFT_LOOP} (K = 78; {RUN_STEPS} steps a call, per step)",
                 lambda: lane.run(RUN_STEPS), per=RUN_STEPS),
        ]  # fmt: skip
    orca = orca_step(s)
    entries.append(
        Case("ORCA (pyrvo)", orca)
        if orca is not None
        else ("ORCA (pyrvo)", "pyrvo not installed (pip install pyrvo)")
    )
    with contextlib.ExitStack() as stack:
        if n <= 2000:
            entries += sumo_cases(n, stack)
        cases = [e for e in entries if isinstance(e, Case)]
        timing = dict(zip([c.name for c in cases], interleaved(cases, repeats), strict=True))
    rows = [
        {"case": e.name, "n": n, "t": timing[e.name]}
        if isinstance(e, Case)
        else {"case": e[0], "n": n, "note": e[1]}
        for e in entries
    ]
    return rows + [{"case": PEAK_MEMORY, "n": n, "peak_mb": peak_memory_mb()}]


PORTABLE = "fast exact, x86-64-v3 (the default: the same bits on any such CPU)"
HOST = "fast exact, compiled for this CPU (BRIDGE_CPU=host: its bits its own)"


def kernel_timing(n: int, repeats: int) -> dict:
    """The fast exact kernel's time per step at N = ``n`` in this process, compiled for
    whatever :func:`bridge.core.jit.target` gives here (a child of :func:`target_rows`).

    Returns:
        :func:`interleaved`'s ``{"median", "min", "max", "repeats"}`` in seconds.
    """
    exact = ModelConfig()
    sim = world_for(n, exact)
    for _ in range(3):
        sim.step()
    s = snapshot_input(sim)
    return interleaved([Case("kernel", lambda: step_arrays(s, exact))], repeats)[0]


def target_rows(n: int, repeats: int, rounds: int = 3) -> list[dict]:
    """What the portable target costs: the fast exact kernel at N = ``n`` in fresh
    processes, compiled for x86-64-v3 and for the host (``BRIDGE_CPU=host``), one of each
    per round in turn (a drifting machine slows both alike); medians and minima over all.
    """
    code = (
        "import json, sys; from bridge.experiments.bench import kernel_timing; "
        "print(json.dumps(kernel_timing(int(sys.argv[1]), int(sys.argv[2]))))"
    )
    runs: dict[str, list[dict]] = {PORTABLE: [], HOST: []}
    for _ in range(rounds):
        for name, extra in ((PORTABLE, {}), (HOST, {"BRIDGE_CPU": "host"})):
            env = {k: v for k, v in os.environ.items() if k != "BRIDGE_CPU"} | extra
            argv = [sys.executable, "-c", code, str(n), str(max(3, repeats // rounds))]
            done = subprocess.run(argv, env=env, check=True, capture_output=True, text=True)
            runs[name].append(json.loads(done.stdout.splitlines()[-1]))
    rows = []
    for name, parts in runs.items():
        t = {
            "median": statistics.median(p["median"] for p in parts),
            "min": min(p["min"] for p in parts),
            "max": max(p["max"] for p in parts),
            "repeats": sum(p["repeats"] for p in parts),
        }
        rows.append({"case": name, "n": n, "t": t})
    return rows


PEAK_MEMORY = "peak resident memory of the bench process so far"
FIRST_RUN = "main job, first run after install (fresh process, empty numba cache)"
SECOND_RUN = "main job, second run (fresh process, numba cache from the first)"


def first_run_rows(steps: int | None = None) -> list[dict]:
    """`bridge run scenarios/polygon.sumocfg` twice in fresh processes, the first with an
    empty numba cache: a user's first run after the install (which built bridge._aot,
    if it could) and their second. One sample each: the process's seconds of wall time
    and the run's own steps/s (its ``summary.json``: the loop with its trace and FCD).

    Args:
        steps: ``--steps`` for both (default: the scenario's 3000).
    """
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "NUMBA_CACHE_DIR": f"{tmp}/numba"}
        extra = [] if steps is None else ["--steps", str(steps)]
        for k, name in enumerate((FIRST_RUN, SECOND_RUN)):
            argv = [
                sys.executable,
                "-m",
                "bridge",
                "run",
                str(SCENARIO / "polygon.sumocfg"),
                "--out",
                f"{tmp}/run{k}",
                "--quiet",
                *extra,
            ]
            t = time.perf_counter()
            subprocess.run(argv, env=env, check=True, capture_output=True, timeout=600)
            wall = time.perf_counter() - t
            summary = json.loads((Path(tmp) / f"run{k}" / "summary.json").read_text())
            rows.append(
                {"case": name, "n": 50, "wall_s": wall, "steps_per_s": summary["steps_per_s"]}
            )
    return rows


def peak_memory_mb() -> float:
    """The process's peak resident set size so far (MB, 10^6 bytes; Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 1e6


def ratios(rows: list[dict]) -> list[tuple[str, float, float]]:
    """Ratios between cases at the same N, of the medians and of the minima (the minima
    are less sensitive to a loaded or noisy machine)."""
    by = {(r["n"], r["case"].split(":")[0].split(" (")[0]): r for r in rows if "t" in r}
    out = []
    for n in sorted({r["n"] for r in rows}):

        def get(key, n=n):
            r = by.get((n, key))
            return (r["t"]["median"], r["t"]["min"]) if r else None

        base, fast = get("baseline"), get("fast exact")
        portable, host = get(PORTABLE.split(" (")[0]), get(HOST.split(" (")[0])
        cut, orca = get(f"cut-off {BENCH_CUTOFF:g}"), get("ORCA")
        kinds, walls = get(KIND_CASE), get(WALL_CASE)
        full, sumo = get("full loop step"), get("SUMO-coupled step")
        bare, loop = get("bare libsumo move-and-step loop"), get(LOOP)
        kernel = fast if n <= 2000 else cut  # what the loop's world steps with
        pairs = [
            (
                f"N={n}: speed-up against the torch reference (not a straightforward autograd "
                "step: see README) = baseline / fast exact",
                base,
                fast,
            ),
            (f"N={n}: fast exact / cut-off", fast, cut),
            (f"N={n}: the portable target's cost = x86-64-v3 / this CPU's", portable, host),
            (f"N={n}: cut-off / ORCA (target <= 2)", cut, orca),
            (f"N={n}: the kinds path's cost = a person kind given / fast exact", kinds, fast),
            (f"N={n}: the walls' cost = 40 wall segments / fast exact", walls, fast),
        ]
        target = " (target <= 1.25)" if n == 50 else " (target <= 1.1)"
        pairs.append((f"N={n}: the loop's cost = {LOOP} / kernel{target}", loop, kernel))
        pairs.append((f"N={n}: a record a step = full loop step / {LOOP}", full, loop))
        drift = get(DRIFT_LOOP)
        pairs.append(
            (f"N={n}: the sub-step lane = {DRIFT_STEP} / Coupling.run", get(DRIFT_STEP), drift)
        )
        pairs.append((f"N={n}: sub-steps' loop cost = {DRIFT_LOOP} / kernel", drift, kernel))
        if n == 50:
            pairs.append((f"N={n}: {LOOP} / ORCA (target <= 0.55)", loop, orca))
        for name, a, b in pairs:
            if a and b:
                out.append((name, a[0] / b[0], a[1] / b[1]))
        for name, a, target in (
            ("SUMO-coupled step", sumo, ""),
            (SUMO_LOOP, get(SUMO_LOOP), " (target <= 60)" if n == 50 else ""),
        ):
            if a and bare and fast:
                out.append(
                    (
                        f"N={n}: {name} - (bare libsumo + fast exact), us{target}",
                        (a[0] - bare[0] - fast[0]) * 1e6,
                        (a[1] - bare[1] - fast[1]) * 1e6,
                    )
                )
    wall = {r["case"]: r["wall_s"] for r in rows if "wall_s" in r}
    if FIRST_RUN in wall and SECOND_RUN in wall:  # one sample each: both columns alike
        d = wall[FIRST_RUN] - wall[SECOND_RUN]
        out.append(("main job: first run - second run, seconds (target <= 4)", d, d))
    rate = {r["case"]: r["steps_per_s"] for r in rows if "steps_per_s" in r}
    if SECOND_RUN in rate:  # (its summary.json's rate: a ratio table's row, not a ratio)
        sps = rate[SECOND_RUN]
        name = "main job, second run: steps/s, trace and FCD included (target >= 2500)"
        out.append((name, sps, sps))
    return out


def table(rows: list[dict], rat: list[tuple[str, float]]) -> str:
    lines = [
        "| case | N | median ms | min ms | max ms | steps/s |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        if "wall_s" in r and "peak_mb" in r:  # (n: rows)
            lines.append(
                f"| {r['case']} | {r['n']} rows | {r['wall_s']:.1f} s wall | "
                f"{r['peak_mb']:.0f} MB peak | | |"
            )
        elif "peak_mb" in r:
            lines.append(f"| {r['case']} | {r['n']} | {r['peak_mb']:.0f} MB | | | |")
        elif "wall_s" in r:
            sps = f"{r['steps_per_s']:.0f}" if "steps_per_s" in r else ""
            lines.append(f"| {r['case']} | {r['n']} | {r['wall_s']:.2f} s wall | | | {sps} |")
        elif "t" in r:
            t = r["t"]
            lines.append(
                f"| {r['case']} | {r['n']} | {t['median'] * 1e3:.3f} | "
                f"{t['min'] * 1e3:.3f} | {t['max'] * 1e3:.3f} | {_rate(1 / t['median'])} |"
            )
        else:
            lines.append(f"| {r['case']} | {r['n']} | {r['note']} | | | |")
    lines += ["", "| ratio | of medians | of minima |", "|---|---:|---:|"]
    lines += [f"| {k} | {v:.2f} | {w:.2f} |" for k, v, w in rat]
    return "\n".join(lines)


def run_bench(ns: list[int], quick: bool, out: Path | None, fcd: list[int] = ()) -> str:
    """Run every case for each N (and :func:`fcd_rows` for ``fcd``); print and
    (optionally) write JSON."""
    rows = []
    for n in ns:
        if quick:
            repeats = 20 if n <= 1000 else 5
        else:
            repeats = 200 if n <= 100 else 30 if n <= 2000 else 10
        rows += cases_for(n, repeats)
        if n <= TARGET_MAX_N:
            rows += target_rows(n, repeats)
    if 50 in ns:
        rows += first_run_rows()
    rows += fcd_rows(list(fcd))
    rat = ratios(rows)
    meta = {
        "version": VERSION,
        "machine": platform.machine(),
        "cpu": cpu_name(),
        "target": jit.target()[0],  # (the CPU the kernels are compiled for)
        "cpus": _cpus(),
        "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY", "unset: libgomp spins"),
        "torch_threads": torch.get_num_threads(),
        "cutoff": BENCH_CUTOFF,
        "cutoff_pair_bounds": pair_bounds(BENCH_CUTOFF, 1e6, 1e6, 2.0),
    }
    if out is not None:
        ratio_json = {k: {"of_medians": v, "of_minima": w} for k, v, w in rat}
        out.write_text(json.dumps({"meta": meta, "rows": rows, "ratios": ratio_json}, indent=2))
    return table(rows, rat)


def _rate(per_s: float) -> str:
    """Steps per second, with decimals where few (0.85, not 1)."""
    return f"{per_s:.0f}" if per_s >= 10 else f"{per_s:.2f}"


def _cpus() -> int:
    return len(os.sched_getaffinity(0))


#: the synthetic city's vTypes: a learning type (its bridge.* param marks it) and a car
CITY_VTYPES = (
    '<additional>\n  <vType id="learner" length="5.2" width="2.8" maxSpeed="3">\n'
    '    <param key="bridge.eta" value="0.5"/>\n  </vType>\n'
    '  <vType id="car" vClass="passenger"/>\n</additional>\n'
)
CITY_BODIES = 2000  # 20 learners, 990 cars, 990 pedestrians (DEFAULT_PEDTYPE)
#: SUMO's tabular FCD columns (bridge/sumo/SUMO.md), as the city's file holds them
CITY_SCHEMA = pa.schema(
    [("timestep_time", pa.float64()), ("vehicle_id", pa.string()), ("vehicle_type", pa.string())]
    + [(f"vehicle_{c}", pa.float64()) for c in ("x", "y", "angle", "speed")]
)


def city_fcd(path: Path, rows: int, seed: int = 0) -> None:
    """A synthetic city's FCD in SUMO's Parquet layout: :data:`CITY_BODIES` bodies on a
    1 km torus for ``rows / CITY_BODIES`` steps of 1 s, each turning by a few degrees a
    step (cars 10 m/s, learners 3, pedestrians 1.3), written in batches of 250 steps."""
    rng = np.random.default_rng(seed)
    n, side = CITY_BODIES, 1000.0
    kind = np.repeat([0, 1, 2], [20, (n - 20) // 2, n - 20 - (n - 20) // 2])
    types = np.array(["learner", "car", "DEFAULT_PEDTYPE"], dtype=object)[kind]
    ids = np.array([f"{'lvp'[k]}{i}" for i, k in enumerate(kind)], dtype=object)
    speed = np.array([3.0, 10.0, 1.3])[kind]
    pos, angle = rng.uniform(0.0, side, (n, 2)), rng.uniform(0.0, 360.0, n)
    steps = rows // n
    with pq.ParquetWriter(path, CITY_SCHEMA) as w:
        for first in range(0, steps, 250):
            cols: dict[str, list] = {k: [] for k in CITY_SCHEMA.names}
            for k in range(first, min(steps, first + 250)):
                angle = (angle + rng.normal(0.0, 5.0, n)) % 360.0
                s, c = libm.sin_cos(np.deg2rad(angle))
                pos = (pos + speed[:, None] * np.column_stack((s, c))) % side
                for name, v in zip(
                    CITY_SCHEMA.names,
                    (np.full(n, float(k)), ids, types, pos[:, 0], pos[:, 1], angle, speed),
                    strict=True,
                ):
                    cols[name].append(v)
            w.write_table(pa.table({k: np.concatenate(v) for k, v in cols.items()}, CITY_SCHEMA))


def fcd_rows(counts: list[int]) -> list[dict]:
    """``bridge analyse`` of :func:`city_fcd` files of ``counts`` rows, each in a fresh
    process: wall time and that process's peak resident memory."""
    code = (
        "import resource, sys; from bridge.cli import main; "
        "code = main(['analyse', sys.argv[1], '--vtypes', sys.argv[2], '--out', sys.argv[3]]); "
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 1e6); "
        "sys.exit(code)"
    )
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        vtypes = Path(tmp) / "city.add.xml"
        vtypes.write_text(CITY_VTYPES)
        for count in counts:
            fcd = Path(tmp) / f"city-{count}.parquet"
            city_fcd(fcd, count)
            t = time.perf_counter()
            argv = [sys.executable, "-c", code, str(fcd), str(vtypes), f"{tmp}/a{count}"]
            done = subprocess.run(argv, check=True, capture_output=True, text=True)
            wall = time.perf_counter() - t
            peak = float(done.stdout.strip().splitlines()[-1])
            name = f"analyse a synthetic city FCD ({CITY_BODIES} bodies, Parquet)"
            rows.append({"case": name, "n": count, "wall_s": wall, "peak_mb": peak})
            fcd.unlink()
    return rows


def bench_command(o: BenchOptions) -> int:
    """``bridge bench``: every case for each N, the table printed (and ``--json``)."""
    if o.ns or o.fcd_rows:
        print(run_bench(list(o.ns), o.quick, o.json if not o.city else None, list(o.fcd_rows)))
    if o.city:
        steps = o.city_steps or (300 if o.quick else 600)
        rounds = 1 if o.quick else 3
        if o.city == "instructions":
            rows = (
                counted_files(*o.city_files, steps) if o.city_files else counted_rows(steps=steps)
            )
            print(counted_table(rows))
        else:
            rows = (
                file_rows(*o.city_files, steps, rounds)
                if o.city_files
                else city_rows(steps=steps, rounds=rounds)
            )
            print(city_table(rows))
        if o.json is not None:
            o.json.write_text(json.dumps({"city": rows}, indent=2))
    return 0
