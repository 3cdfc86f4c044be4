"""``python -m bridge bench --city``: the bridge on a generated city against plain SUMO.

A city is generated into a temporary folder at bench time (nothing large is committed):
a ``netgenerate`` grid of 11 x 11 junctions 200 m apart with sidewalks, vehicle trips and
walking persons written in Python (SUMO routes them as they depart), and 20 learners in
an off-road block: a 40 m ``bridge.driving`` square in the middle of one grid cell, 80 m
from the nearest lane, as ``scenarios/cities/setup.sh`` adds learners to a real city (the
polygon scenario's 5.2 x 2.8 m car at maxSpeed 0.2 m/s, lambdas given for the paper's car).

Traffic is *near* (trips and walks between the streets around the block: a fixed demand)
and *far* (trips and walks between streets at least :data:`FAR_M` from the block, scaled
by the run's factor); the base factor gives about :data:`BASE_BODIES` running bodies by
the end of the run. Each factor runs twice, each run in a fresh process, its CPU time
taken inside that process once its imports are done: plain libsumo on the city without
the learners' files, stepped to the same end with the same SUMO outputs (the scenario's
tripinfo), and ``bridge run`` on the city with its learners (its own outputs: trace, FCD of
the learners and the bodies within 100 m, summary). The rows: both CPU times, their ratio
(target <= 1.2) and the bridge's overhead per step over plain SUMO at each factor (target:
within 20 % of the base factor's).

``bench --city instructions`` measures the same pairs in instructions (valgrind's
callgrind, :func:`counted_rows`): one run's CPU time on this 2-core VM varied 3.4x
between its phases, the same run's instruction count by under 0.1 %, so the ratio and the
overhead's change with far traffic can be read on counts, not on the least of a few
noisy times (which still show what the memory hierarchy adds: bench.md round 17).

``--city-files WITH.sumocfg,PLAIN.sumocfg`` runs either form on a user's own city instead
(:func:`file_rows`, :func:`counted_files`: bench.md round 21 counts Bologna).
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from bridge.core.errors import ConfigError
from bridge.sumo.launch import binary

GRID_JUNCTIONS = 11  # per side
GRID_M = 200.0  # between junctions
BLOCK_CENTRE = (300.0, 300.0)  # the middle of a grid cell, m
BLOCK_SIDE_M = 40.0
FAR_M = 700.0  # far traffic: both ends' edges at least this far from the block's centre
NEAR_M = 320.0  # near traffic: both ends' edges within this of the block's centre
BASE_BODIES = 2000  # running vehicles and persons at the end of a base-factor run
STEP_S = 1.0
LEARNERS = 20
SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
BUNDLED_STEPS = 1000  # SUMO steps of the bundled scenarios' pairs
#: vehicles and persons departing per second at factor 1: far, near
FAR_RATE = {"vehicle": 3.5, "person": 2.0}
NEAR_RATE = {"vehicle": 0.15, "person": 0.1}

LEARNER_VTYPE = """    <vType id="learner" length="5.2" width="2.8" minGap="2.5" maxSpeed="0.2">
        <param key="bridge.lambda1" value="1e6"/>
        <param key="bridge.lambda2" value="1e6"/>
        <param key="bridge.lambda_units" value="paper"/>
        <param key="bridge.arrival_radius" value="13"/>
    </vType>
"""

SUMOCFG = """<?xml version="1.0" encoding="UTF-8"?>
<configuration>
    <input>
        <net-file value="city.net.xml"/>
        <route-files value="{routes}"/>
        <additional-files value="{additional}"/>
    </input>
    <time>
        <begin value="0"/>
        <end value="{end:g}"/>
        <step-length value="{step:g}"/>
    </time>
    <output>
        <tripinfo-output value="{name}.trips.xml"/>
    </output>
    <report>
        <no-warnings value="true"/>
        <no-step-log value="true"/>
    </report>
</configuration>
"""


def grid_net(folder: Path) -> Path:
    """``city.net.xml``: the grid (``netgenerate``, sidewalks guessed, 50 km/h)."""
    net = folder / "city.net.xml"
    argv = [
        binary("netgenerate"), "--grid", "--grid.number", str(GRID_JUNCTIONS),
        "--grid.length", repr(GRID_M), "--sidewalks.guess", "true",
        "--default.speed", "13.89", "--default.lanenumber", "2",
        "--default-junction-type", "traffic_light", "--crossings.guess", "true",
        "--no-warnings", "-o", str(net),
    ]  # fmt: skip
    done = subprocess.run(argv, capture_output=True, text=True)
    if done.returncode != 0:
        raise ConfigError(f"netgenerate failed: {done.stderr.strip()[-300:]}")
    return net


def street_edges() -> tuple[list[str], np.ndarray]:
    """The grid's street edges (ids as ``netgenerate`` names them: ``A0A1``) and their
    midpoints ``[n, 2]`` m, computed from the grid (no net parsing)."""
    names = [chr(ord("A") + i) for i in range(GRID_JUNCTIONS)]
    ids, mid = [], []
    for i in range(GRID_JUNCTIONS):
        for j in range(GRID_JUNCTIONS):
            for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                k, m = i + di, j + dj
                if 0 <= k < GRID_JUNCTIONS and 0 <= m < GRID_JUNCTIONS:
                    ids.append(f"{names[i]}{j}{names[k]}{m}")
                    mid.append(((i + k) * GRID_M / 2, (j + m) * GRID_M / 2))
    return ids, np.array(mid)


def demand(folder: Path, factor: float, end_s: float, seed: int = 0) -> Path:
    """``demand.rou.xml``: trips and walking persons, sorted by departure.

    Far ones (both ends :data:`FAR_M` or more from the block) at ``factor`` x
    :data:`FAR_RATE`, near ones (both ends within :data:`NEAR_M`) at :data:`NEAR_RATE`,
    each kind a Poisson stream over ``[0, end_s)``.
    """
    rng = np.random.default_rng(seed)
    ids, mid = street_edges()
    dist = np.hypot(*(mid - np.array(BLOCK_CENTRE)).T)
    pools = {"far": np.flatnonzero(dist >= FAR_M), "near": np.flatnonzero(dist <= NEAR_M)}
    entries = []
    for where, rates, scale in (("far", FAR_RATE, factor), ("near", NEAR_RATE, 1.0)):
        pool = pools[where]
        for kind, rate in rates.items():
            n = rng.poisson(rate * scale * end_s)
            times = np.sort(rng.uniform(0.0, end_s, n))
            ends = rng.choice(pool, (n, 2))
            for k, (t, (a, b)) in enumerate(zip(times, ends, strict=True)):
                if a == b:
                    continue
                name = f"{where}_{kind[0]}{k}"
                if kind == "vehicle":
                    line = (
                        f'    <trip id="{name}" depart="{t:.2f}" from="{ids[a]}" to="{ids[b]}" '
                        'departLane="best" departSpeed="max"/>'
                    )
                else:
                    line = (
                        f'    <person id="{name}" depart="{t:.2f}">'
                        f'<walk from="{ids[a]}" to="{ids[b]}"/></person>'
                    )
                entries.append((round(t, 2), line))
    entries.sort(key=lambda e: e[0])
    path = folder / "demand.rou.xml"
    body = "\n".join(line for _, line in entries)
    path.write_text(f'<?xml version="1.0" encoding="UTF-8"?>\n<routes>\n{body}\n</routes>\n')
    return path


def city(folder: Path, factor: float, end_s: float, seed: int = 0) -> dict[str, Path]:
    """The city's files in ``folder``: the net, the demand at ``factor``, the learners'
    route and additional files, and two sumocfgs: ``bridge`` (with the learners) and
    ``plain`` (without them, for plain SUMO)."""
    folder.mkdir(parents=True, exist_ok=True)
    grid_net(folder)
    demand(folder, factor, end_s, seed)
    cx, cy, h = *BLOCK_CENTRE, BLOCK_SIDE_M / 2
    corners = ((cx - h, cy - h), (cx + h, cy - h), (cx + h, cy + h), (cx - h, cy + h))
    shape = " ".join(f"{x:g},{y:g}" for x, y in corners)
    (folder / "block.add.xml").write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n<additional>\n'
        + LEARNER_VTYPE
        + f'    <poly id="block" type="bridge.driving" shape="{shape}"/>\n</additional>\n'
    )
    learners = "\n".join(
        f'    <vehicle id="learner.{i}" type="learner" depart="0"/>' for i in range(LEARNERS)
    )
    (folder / "learners.rou.xml").write_text(f"<routes>\n{learners}\n</routes>\n")
    (folder / "empty.add.xml").write_text("<additional/>\n")
    files = {}
    for name, routes, additional in (
        ("bridge", "demand.rou.xml,learners.rou.xml", "block.add.xml"),
        ("plain", "demand.rou.xml", "empty.add.xml"),
    ):
        cfg = folder / f"{name}.sumocfg"
        text = SUMOCFG.format(
            routes=routes, additional=additional, end=end_s, step=STEP_S, name=name
        )
        cfg.write_text(text)
        files[name] = cfg
    return files


#: run in a fresh process: CPU seconds of the work alone (after the imports), as JSON
CHILD = """
import json, sys, time
import libsumo
kind, cfg, steps, out = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
extra = json.loads(sys.argv[5])
clock = {"first": None, "in_steps": 0.0}
sumo_step = libsumo.simulationStep

def timed_step(*args):
    t = time.process_time()
    if clock["first"] is None:
        clock["first"] = t
    sumo_step(*args)
    clock["in_steps"] += time.process_time() - t

libsumo.simulationStep = timed_step  # (the backend calls it through the module)
result = {}
if kind != "plain":
    t = time.process_time()
    import scipy.optimize  # (imported when the summary fits the loss decay)
    import bridge.experiments.runs
    import bridge.policies.learned  # (imported by name when the run builds its policy)
    from bridge.cli import main
    result["imports_s"] = time.process_time() - t
if steps == 0:  # the imports alone (counted: the instructions every run pays first)
    print(json.dumps(result))
    sys.exit(0)
if kind == "plain":
    t = time.process_time()
    libsumo.start(["sumo", "-c", cfg] + extra)
    for _ in range(steps):
        libsumo.simulationStep()
    result["running"] = libsumo.vehicle.getIDCount() + libsumo.person.getIDCount()
    libsumo.close()
else:
    argv = ["run", cfg, "--steps", str(steps - 2), "--quiet", "--out", out] + extra
    t = time.process_time()
    if kind == "profile":
        import cProfile
        prof = cProfile.Profile()
        code = prof.runcall(main, argv)
        prof.dump_stats(out + ".prof")
    else:
        code = main(argv)
    if code != 0:
        sys.exit(code)
    result["sense_m"] = json.load(open(out + "/summary.json")).get("sense_m")
end = time.process_time()
result.update(cpu_s=end - t, setup_s=clock["first"] - t, steps_s=clock["in_steps"])
print(json.dumps(result))
"""


def child_argv(kind: str, cfg: Path, steps: int, out: Path, extra=()) -> list[str]:
    """The command line of one run of :data:`CHILD` in a fresh Python (``extra``: more
    options for the run, as JSON)."""
    extra = json.dumps(list(extra))
    return [sys.executable, "-c", CHILD, kind, str(cfg), str(steps), str(out), extra]


def child(kind: str, cfg: Path, steps: int, out: Path, extra=()) -> dict:
    """One run of :data:`CHILD` (``kind``: plain, bridge or profile) in a fresh process.

    SUMO's time at the end is the same for both: plain SUMO steps ``steps`` times, the
    bridge runs ``steps - 2`` model steps after its two first SUMO steps. Returns CPU
    seconds: ``cpu_s`` (all the run), ``setup_s`` (until its first SUMO step: reading the
    scenario, SUMO's start), ``steps_s`` (inside SUMO's steps); plain's ``running`` (bodies
    at the end), the bridge's ``imports_s`` (its modules, scipy, pyarrow: once, not in
    ``cpu_s``) and ``sense_m`` (its summary's reach).
    """
    argv = child_argv(kind, cfg, steps, out, extra)
    done = subprocess.run(argv, capture_output=True, text=True, cwd=cfg.parent, timeout=1800)
    if done.returncode != 0:
        raise ConfigError(f"bench --city: a {kind} run failed: {_last_word(done.stderr)}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def _last_word(stderr: str, code: int = 1) -> str:
    """A failed run's last line (a traceback's is the error), not valgrind's own lines
    (``==pid==``): the one line a refusal shows."""
    said = [x for x in stderr.splitlines() if x.strip() and not x.startswith("==")]
    return said[-1].strip()[-400:] if said else f"exit {code}"


def pair(plain_cfg: Path, bridge_cfg: Path, steps: int, rounds: int, tmp: Path) -> dict:
    """``rounds`` alternations of plain SUMO and the bridge on the same files; of each the
    run with the least CPU time (this VM's speed drifts: the least disturbed run).

    ``loop``: the CPU time after the first SUMO step (the steps, the bridge's work between
    them, closing and writing the outputs): the per-step overhead compares these. The
    spread: ``ratio_range`` (least, most) of each round's ratio (its two runs side by side
    in time), ``between_ms_per_step`` (least, most) of the bridge's CPU time per step
    outside SUMO's steps after its set-up (measured inside one process: no other run's
    noise).
    """
    runs: dict[str, list[dict]] = {"plain": [], "bridge": []}
    for k in range(rounds):
        for kind, cfg in (("plain", plain_cfg), ("bridge", bridge_cfg)):
            runs[kind].append(child(kind, cfg, steps, tmp / f"{kind}{k}"))
    ratios = [b["cpu_s"] / p["cpu_s"] for p, b in zip(runs["plain"], runs["bridge"], strict=True)]
    between = [1e3 * (b["cpu_s"] - b["setup_s"] - b["steps_s"]) / steps for b in runs["bridge"]]
    row = {
        "steps": steps,
        "rounds": rounds,
        "ratio_range": (min(ratios), max(ratios)),
        "between_ms_per_step": (min(between), max(between)),
    }
    for kind, done in runs.items():
        best = min(done, key=lambda r: r["cpu_s"])
        row.update({f"{kind}_{key}": value for key, value in best.items()})
        row[f"{kind}_loop_s"] = best["cpu_s"] - best["setup_s"]
    row["ratio"] = row["bridge_cpu_s"] / row["plain_cpu_s"]
    row["loop_ratio"] = row["bridge_loop_s"] / row["plain_loop_s"]
    row["overhead_ms_per_step"] = 1e3 * (row["bridge_loop_s"] - row["plain_loop_s"]) / steps
    row["sumo_overhead_ms_per_step"] = 1e3 * (row["bridge_steps_s"] - row["plain_steps_s"]) / steps
    return row


#: valgrind's instruction counter (callgrind, no cache simulation): the same count for the
#: same run (within 0.1 %) whatever else the machine does, where one SUMO run's CPU time
#: on this 2-core VM varied 3.4x between its phases (bench.md round 17)
COUNTER = ("valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null")
#: the short runs the per-step overhead subtracts (set-up, SUMO's start and first steps,
#: closing, writing the outputs)
SHORT_STEPS = 3


def counted(jobs: list[tuple[str, Path, int, Path]]) -> list[tuple[int, dict]]:
    """``(instructions, CHILD's JSON)`` of each ``(kind, cfg, steps, out)`` run of
    :data:`CHILD` under :data:`COUNTER` (steps 0: its imports alone), two at a time: a
    count does not depend on what runs beside it. Python's hash seed is fixed (0), so the
    same run counts the same."""
    if shutil.which(COUNTER[0]) is None:
        raise ConfigError("bench --city instructions needs valgrind (its callgrind) on PATH")
    env = {**os.environ, "PYTHONHASHSEED": "0"}
    results = []
    for k in range(0, len(jobs), 2):
        started = []
        for kind, cfg, steps, out in jobs[k : k + 2]:
            started.append(
                subprocess.Popen(
                    [*COUNTER, *child_argv(kind, cfg, steps, out)],
                    stdout=subprocess.PIPE,
                    stderr=subprocess.PIPE,
                    text=True,
                    cwd=cfg.parent,
                    env=env,
                )
            )
        try:
            for proc, job in zip(started, jobs[k : k + 2], strict=True):
                out, err = proc.communicate()
                total = re.findall(r"Collected : (\d+)", err)
                if proc.returncode != 0 or not total:
                    # the run's last word, not valgrind's (its lines start with ==pid==)
                    tail = _last_word(err, proc.returncode)
                    raise ConfigError(f"bench --city instructions: a {job[0]} run failed: {tail}")
                results.append((int(total[-1]), json.loads(out.strip().splitlines()[-1])))
        finally:  # (a failed or interrupted bench leaves no counted run behind)
            for proc in started:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
    return results


def counted_rows(factors=(0.5, 1.0, 2.0), steps: int = 600) -> list[dict]:
    """For each far-traffic factor, the generated city (:func:`city`) run by plain SUMO and
    by the bridge under the instruction counter: ``steps`` and :data:`SHORT_STEPS` steps
    each, and each kind's imports alone once. ``ratio``: the runs' instructions after the
    imports (set-up included), bridge over plain, as ``bench --city``'s CPU ratio;
    ``overhead_per_step``: the bridge's instructions per step beyond plain SUMO's between
    the short and the full run (set-up, closing and outputs cancel)."""
    rows = []
    with tempfile.TemporaryDirectory(prefix="bridge-city-") as tmp:
        tmp = Path(tmp)
        imports = _counted_imports(tmp)
        for factor in factors:
            folder = tmp / f"city-{factor:g}"
            files = city(folder, factor, steps * STEP_S)
            counts = _counted_runs(files["plain"], files["bridge"], (SHORT_STEPS, steps), folder)
            row = _counted_row(f"city, far traffic x{factor:g}", steps, imports, counts)
            rows.append({**row, "factor": factor})
    return rows


def counted_files(bridge_cfg: Path, plain_cfg: Path, steps: int) -> list[dict]:
    """A user's city under the instruction counter: ``bridge_cfg`` (the scenario with its
    learners) run by the bridge, ``plain_cfg`` (the same files without them, the same SUMO
    outputs) by plain libsumo, each for :data:`SHORT_STEPS`, ``steps // 2`` and ``steps``
    SUMO steps, and each kind's imports alone. Each run writes the SUMO outputs its
    sumocfg names, where it names them, as a run of it would.

    Returns:
        One row as :func:`counted_rows`' (no ``factor``), and ``halves``: the bridge's
        overhead per step over the run's first and second halves (instructions), which
        a city whose traffic grows with time tells apart.
    """
    half = steps // 2
    if half <= SHORT_STEPS:
        raise ConfigError(f"--city-steps must exceed {2 * SHORT_STEPS + 1}, got {steps}")
    with tempfile.TemporaryDirectory(prefix="bridge-city-") as tmp, _files_hint():
        tmp = Path(tmp)
        imports = _counted_imports(tmp)
        counts = _counted_runs(plain_cfg, bridge_cfg, (SHORT_STEPS, half, steps), tmp)
    row = _counted_row(str(bridge_cfg), steps, imports, counts[:2] + counts[4:])
    (ps, _), (bs, _), (ph, _), (bh, _), (pl, _), (bl, _) = counts
    row["halves"] = (
        ((bh - bs) - (ph - ps)) / (half - SHORT_STEPS),
        ((bl - bh) - (pl - ph)) / (steps - half),
    )
    return [row]


def _counted_imports(tmp: Path) -> tuple[int, int]:
    """Instructions of each kind's imports alone (plain, bridge)."""
    stub = tmp / "none.sumocfg"  # (the imports alone read no scenario)
    (plain0, _), (bridge0, _) = counted([("plain", stub, 0, tmp), ("bridge", stub, 0, tmp)])
    return plain0, bridge0


def _counted_runs(plain_cfg: Path, bridge_cfg: Path, lengths, folder: Path) -> list:
    """:func:`counted` of plain and bridge runs of each of ``lengths`` steps, in the order
    plain, bridge for each length."""
    jobs = [
        (kind, cfg, n, folder / f"{kind}{n}")
        for n in lengths
        for kind, cfg in (("plain", plain_cfg), ("bridge", bridge_cfg))
    ]
    return counted(jobs)


def _counted_row(case: str, steps: int, imports: tuple[int, int], counts: list) -> dict:
    """A row of :func:`counted_table` from the imports' counts and those of a short and a
    full run of each kind (``[(plain short), (bridge short), (plain full), (bridge
    full)]``, each ``(instructions, CHILD's JSON)``)."""
    plain0, bridge0 = imports
    (ps, _), (bs, _), (pl, plain), (bl, _) = counts
    return {
        "case": case,
        "steps": steps,
        "plain_running": plain["running"],
        "plain_instructions": pl - plain0,
        "bridge_instructions": bl - bridge0,
        "plain_setup_instructions": ps - plain0,
        "bridge_setup_instructions": bs - bridge0,
        "bridge_imports_instructions": bridge0 - plain0,
        "ratio": (bl - bridge0) / (pl - plain0),
        "loop_ratio": (bl - bs) / (pl - ps),
        "overhead_per_step": ((bl - bs) - (pl - ps)) / (steps - SHORT_STEPS),
        "plain_per_step": (pl - ps) / (steps - SHORT_STEPS),
    }


def counted_table(rows: list[dict]) -> str:
    """:func:`counted_rows` as a Markdown table, and the overhead's change against the
    base factor's (target: within 20 %)."""
    lines = [
        "| case | bodies running at the end | plain libsumo G instructions (set-up) | bridge "
        "G instructions (set-up) | ratio (target <= 1.2) | after set-up | plain SUMO M "
        "instructions/step | bridge overhead M instructions/step |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['case']} | {r['plain_running']} | {r['plain_instructions'] / 1e9:.2f} "
            f"({r['plain_setup_instructions'] / 1e9:.2f}) | "
            f"{r['bridge_instructions'] / 1e9:.2f} ({r['bridge_setup_instructions'] / 1e9:.2f})"
            f" | {r['ratio']:.3f} | {r['loop_ratio']:.3f} | {r['plain_per_step'] / 1e6:.2f} "
            f"| {r['overhead_per_step'] / 1e6:.3f} |"
        )
    base = [r for r in rows if r.get("factor") == 1.0]
    for r in rows:
        if base and r.get("factor") is not None and r is not base[0]:
            change = r["overhead_per_step"] / base[0]["overhead_per_step"] - 1.0
            lines.append(
                f"\nfar traffic x{r['factor']:g}: the bridge's overhead per step "
                f"{100 * change:+.1f} % of the base factor's (target: within 20 %)"
            )
        if "halves" in r:
            first, second = r["halves"]
            lines.append(
                f"\n{r['case']}: the bridge's overhead per step {first / 1e6:.3f} M "
                f"instructions over the first half of the run, {second / 1e6:.3f} M over the "
                f"second ({100 * (second / first - 1.0):+.1f} %)"
            )
    imports = max(r["bridge_imports_instructions"] for r in rows)
    lines.append(
        f"\nInstructions counted by valgrind's callgrind (the same run counts the same within "
        f"0.1 %, whatever else the machine does); not counted: the bridge's imports "
        f"({imports / 1e9:.2f} G "
        f"instructions more than plain libsumo's, once per process). Set-up: a run of "
        f"{SHORT_STEPS} steps; the overhead per step: the full run less that one."
    )
    return "\n".join(lines)


def city_rows(factors=(0.5, 1.0, 2.0), steps: int = 600, rounds: int = 2) -> list[dict]:
    """For each far-traffic factor, a generated city (:func:`city`) run by plain SUMO and
    by the bridge (:func:`pair`); then the same pair on the bundled polygon and mixed
    scenarios (their own files for both: the learners wait on the depot in plain SUMO)."""
    rows = []
    with tempfile.TemporaryDirectory(prefix="bridge-city-") as tmp:
        for factor in factors:
            folder = Path(tmp) / f"city-{factor:g}"
            files = city(folder, factor, steps * STEP_S)
            row = pair(files["plain"], files["bridge"], steps, rounds, folder)
            rows.append({"case": f"city, far traffic x{factor:g}", "factor": factor, **row})
        for name in ("polygon", "mixed"):
            folder = Path(tmp) / name
            folder.mkdir()
            cfg = SCENARIOS / f"{name}.sumocfg"
            rows.append(
                {
                    "case": f"scenarios/{name}.sumocfg",
                    **pair(cfg, cfg, BUNDLED_STEPS, rounds, folder),
                }
            )
    return rows


def file_rows(bridge_cfg: Path, plain_cfg: Path, steps: int, rounds: int = 2) -> list[dict]:
    """A user's city timed as :func:`city_rows` times the generated one (:func:`pair`):
    ``bridge_cfg`` by the bridge, ``plain_cfg`` (the same files without the learners) by
    plain libsumo, each run writing the SUMO outputs its sumocfg names."""
    with tempfile.TemporaryDirectory(prefix="bridge-city-") as tmp, _files_hint():
        return [{"case": str(bridge_cfg), **pair(plain_cfg, bridge_cfg, steps, rounds, Path(tmp))}]


@contextlib.contextmanager
def _files_hint():
    """A user's pair that fails says which file goes first."""
    try:
        yield
    except ConfigError as e:
        hint = "--city-files takes the city with its learners first, then its files without them"
        raise ConfigError(f"{e} ({hint})") from None


def city_table(rows: list[dict]) -> str:
    """The rows as a Markdown table, and the overhead's change against the base factor."""
    lines = [
        "| case | bodies running at the end | plain libsumo CPU s (set-up) | bridge CPU s "
        "(set-up) | ratio (target <= 1.2) | rounds' ratios | after set-up | bridge overhead "
        "ms/step (in SUMO's steps) | bridge between steps ms/step | reach m |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        (lo, hi), (b_lo, b_hi) = r["ratio_range"], r["between_ms_per_step"]
        lines.append(
            f"| {r['case']} | {r['plain_running']} | {r['plain_cpu_s']:.2f} "
            f"({r['plain_setup_s']:.2f}) | {r['bridge_cpu_s']:.2f} ({r['bridge_setup_s']:.2f}) "
            f"| {r['ratio']:.2f} | {lo:.2f}-{hi:.2f} | {r['loop_ratio']:.2f} "
            f"| {r['overhead_ms_per_step']:.2f} ({r['sumo_overhead_ms_per_step']:.2f}) "
            f"| {b_lo:.2f}-{b_hi:.2f} | {_reach(r['bridge_sense_m'])} |"
        )
    base = [r for r in rows if r.get("factor") == 1.0]
    for r in rows:
        if base and "factor" in r and r is not base[0]:
            change = r["overhead_ms_per_step"] / base[0]["overhead_ms_per_step"] - 1.0
            # the least time between steps of each: inside one process, so no other run's
            # noise, but without the overhead inside SUMO's steps
            own = r["between_ms_per_step"][0] / base[0]["between_ms_per_step"][0] - 1.0
            lines.append(
                f"\nfar traffic x{r['factor']:g}: overhead per step {100 * change:+.0f} % "
                f"of the base factor's, the bridge's time between steps {100 * own:+.0f} % "
                "(target: within 20 %)"
            )
    imports = max(r["bridge_imports_s"] for r in rows)
    lines.append(
        f"\nNot timed: the bridge's imports (its modules, scipy, pyarrow; up to {imports:.2f} s "
        "CPU, once per process). Set-up: until the first SUMO step (reading the scenario, "
        "SUMO's start). "
        f"CPU times: the least of {rows[0]['rounds']} runs each; rounds' ratios and the "
        "bridge's time between SUMO steps (outside them, after its set-up): least-most."
    )
    return "\n".join(lines)


def _reach(sense) -> str:
    return sense if isinstance(sense, str) else f"{sense:.1f}"
