"""The study, round 2 (issue 30): a learned variant for worlds with walls, chosen by a rule
fixed before any of its runs.

Round 1 (:mod:`bridge.experiments.study`) chose ``safe`` on the paper's world by
collisions alone; it never collides after spawn but leaves cars stuck where streams cross.
This round scores collisions *and* the deadlocked share, over every benchmark world: the
paper's (N = 50, side 5000, 3000 steps), the same at twice the density (N = 100), the
circles, the cross, and the walled doorway, L-shaped square and pillars
(:mod:`bridge.sim.rooms`).

The candidates (:data:`CANDIDATES`) are the three named variants, each with a setting of
the wall kind (:data:`WALL_SETTINGS`). Stage 1: the walls felt as the variant's cars (the
``wall_*`` kind left to the car's own), or λ eight times the car's (the distance where a
wall's φ1 reaches 1 doubles) with an extent of half the car's width (the gap then runs from
the car's side, not its centre). Stage 2, written after stage 1's numbers and before its
own: in stage 1 no candidate had a single arrival in the doorway or among the pillars (every
car circled on the spot, its φ1 from the walls about 2, twice the destination's term), so
stage 2 weakens the wall kind: λ 1/8, 1/64 and 1/512 of the car's, the same extent. The
search seeds are 100-102, disjoint from the evaluation's 0-4. The rule is :data:`RULE`
(:func:`select`), over both stages' candidates, fixed before stage 1.

``python -m bridge.experiments.study_walls OUT`` runs the search on the sweep engine (Ray;
finished trials in OUT are reused) and prints the table and the pick.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd

from bridge.analysis.figures import walled_world_figure
from bridge.core.config import ModelConfig
from bridge.core.variants import VARIANTS
from bridge.experiments.docs import ROOT
from bridge.experiments.spec import Trial, resolve_trial_keys, trial_name
from bridge.experiments.sweep import run_trials
from bridge.sim import rooms
from bridge.sim.presets import BENCHMARKS

SEEDS = (100, 101, 102)
#: world name -> ``bridge kinematic`` keys (``walled``: the wall keys matter there)
WORLDS: dict[str, tuple[dict, bool]] = {
    "polygon": ({"steps": 3000}, False),
    "dense": ({"steps": 3000, "n": 100}, False),
    **{
        name: ({"preset": name, "steps": p.steps}, p.walls is not None)
        for name, p in BENCHMARKS.items()
    },
}
#: name -> (λ factor, extent) of the wall kind, or None: the walls felt as cars; stage 1's
#: two, then stage 2's three
WALL_SETTINGS: dict[str, tuple[float, float] | None] = {
    "as-car": None,
    "wall-kind": (8.0, 70.0),
    "wall-1/8": (1 / 8, 70.0),
    "wall-1/64": (1 / 64, 70.0),
    "wall-1/512": (1 / 512, 70.0),
}
RULE = (
    "Over every world of WORLDS and seeds 100-102: a candidate qualifies when every trial "
    "completed (none diverged, failed or timed out). Unsafe events of a trial: collision "
    "events after spawn plus wall contact events; its deadlocked share: deadlocked_at_end "
    "over its cars. Among the qualifying candidates with no unsafe event and no learner-step "
    "outside the area in any trial, the pick has the lowest mean deadlocked share (ties: the "
    "most mean arrivals per car, then the earlier candidate). If none is clean, the pick has "
    "the lowest sum of its two ranks, by mean unsafe events per 1000 car-steps and by mean "
    "deadlocked share (ties: fewer unsafe events, then the earlier candidate)."
)


def wall_keys(variant: str, setting: str) -> dict:
    """The ``wall_*`` keys of a candidate: none (walls felt as the variant's cars), or λ
    the setting's factor times the variant's and the setting's extent."""
    kind = WALL_SETTINGS[setting]
    if kind is None:
        return {}
    factor, extent = kind
    m = VARIANTS[variant].apply(ModelConfig())
    return {
        "wall_lambda1": factor * m.lambda1,
        "wall_lambda2": factor * m.lambda2,
        "wall_extent": extent,
    }


#: (name, variant, wall setting), in the order ties read
CANDIDATES = tuple(
    (f"{v}/{w}", v, w) for v in ("stabilised", "safe", "lasting") for w in WALL_SETTINGS
)


def trials(seeds=SEEDS) -> tuple[list[Trial], list[dict]]:
    """The engine's trials (a world without walls runs each variant once, its wall keys
    meaning nothing there) and one label row per (candidate, world, seed) naming its
    trial."""
    out: dict[str, Trial] = {}
    rows = []
    for cand, variant, setting in CANDIDATES:
        for world, (keys, walled) in WORLDS.items():
            for seed in seeds:
                run = {"variant": variant, **keys, "seed": seed, "evaluate": True}
                # the routing its rule judged (the walled worlds' own hold is round 4's)
                run["route_hold"] = 0.0
                run["trace_every"] = 100
                if walled:
                    run.update(wall_keys(variant, setting))
                where = f"study-walls {cand} {world} seed {seed}"
                _, run_keys, resolved = resolve_trial_keys(run, where)
                name = trial_name({**run_keys, "world": world}, None, ("world", "seed"))
                out.setdefault(name, Trial(name, run_keys, None, resolved, {"world": world}))
                rows.append({"candidate": cand, "world": world, "seed": seed, "trial": name})
    return list(out.values()), rows


def scores(results: pd.DataFrame, rows: list[dict]) -> pd.DataFrame:
    """Per candidate: ``completed`` (every trial), ``clean`` (no unsafe event, no step
    outside), mean ``unsafe_per_1000``, mean ``deadlocked_share``, mean
    ``arrivals_per_car``; in :data:`CANDIDATES` order."""
    r = results.set_index("trial")
    table = pd.DataFrame(rows).merge(r, left_on="trial", right_index=True, suffixes=("", "_run"))
    cars = table["n"].astype(float)
    wall = table.get("wall_contact_events", pd.Series(0.0, index=table.index)).fillna(0.0)
    outside = table.get("steps_outside_area", pd.Series(0.0, index=table.index)).fillna(0.0)
    unsafe = table["collision_events_after_spawn"].astype(float) + wall
    steps = table["particle_steps"].astype(float)
    table = table.assign(
        ok=table["status"] == "completed",
        unsafe=unsafe,
        outside=outside,
        unsafe_per_1000=1000.0 * unsafe / steps,
        deadlocked_share=table["deadlocked_at_end"].astype(float) / cars,
        arrivals_per_car=table["arrivals"].astype(float) / cars,
    )
    g = table.groupby("candidate", sort=False)
    out = pd.DataFrame(
        {
            "completed": g["ok"].all(),
            "clean": g.apply(
                lambda t: bool((t["unsafe"] == 0).all() and (t["outside"] == 0).all())
            ),
            "unsafe_per_1000": g["unsafe_per_1000"].mean(),
            "deadlocked_share": g["deadlocked_share"].mean(),
            "arrivals_per_car": g["arrivals_per_car"].mean(),
        }
    )
    return out.reindex([c for c, _, _ in CANDIDATES])


def select(table: pd.DataFrame) -> str:
    """:data:`RULE` applied to :func:`scores`' table: the chosen candidate's name.

    Raises:
        ValueError: no candidate completed every trial.
    """
    order = {c: k for k, (c, _, _) in enumerate(CANDIDATES)}
    ok = table[table["completed"]].copy()
    if ok.empty:
        raise ValueError("no candidate completed every trial")
    ok["order"] = [order[c] for c in ok.index]
    clean = ok[ok["clean"]]
    if not clean.empty:
        best = clean.sort_values(
            ["deadlocked_share", "arrivals_per_car", "order"], ascending=[True, False, True]
        )
        return str(best.index[0])
    ok["ranks"] = ok["unsafe_per_1000"].rank(method="min") + ok["deadlocked_share"].rank(
        method="min"
    )
    best = ok.sort_values(["ranks", "unsafe_per_1000", "order"])
    return str(best.index[0])


#: the walled worlds of the evaluation, and the runs its figure draws (seed 0)
WALLED = ("doorway", "l-square", "pillars")
FIGURE_POLICIES = ("routed", "orca")
FIGURE = "scenarios/figures/walls-worlds.png"


def walls_figure(outs=()) -> str:
    """The figure of the evaluation (``bridge reproduce --docs``: the ``compare-walls``
    runs in ``outs[0]``): each walled world, its routes, and where seed 0 of
    :data:`FIGURE_POLICIES` drove; written to :data:`FIGURE`, its markdown returned."""
    results = pd.read_parquet(Path(outs[0]) / "results.parquet") if outs else None
    panels = []
    for name in WALLED:
        p = BENCHMARKS[name]
        layout, _ = p.place(None, 0)
        tracks = {}
        for policy in FIGURE_POLICIES if results is not None else ():
            row = results[
                (results["scenario"] == name)
                & (results["policy"] == policy)
                & (results["seed"] == 0)
            ]
            if len(row):
                trace = pd.read_parquet(Path(row.iloc[0]["dir"]) / "trace.parquet")
                tracks[f"{policy}, seed 0"] = trace[["id", "step", "x", "y"]]
        panels.append(
            {
                "name": name,
                "polygon": np.asarray(p.walls.polygon),
                "obstacles": [np.asarray(o) for o in p.walls.obstacles],
                "routes": rooms.routes(p.walls, layout),
                "tracks": tracks,
            }
        )
    walled_world_figure(panels, ROOT / FIGURE, "routes (dashed) and seed 0's tracks")
    shown = FIGURE.removeprefix("scenarios/")
    return f"![the walled worlds, their routes and seed 0's tracks]({shown})\n"


PICK_COLUMNS = (
    ("collision events after spawn", "collision_events_after_spawn"),
    ("wall contact events", "wall_contact_events"),
    ("learner-steps outside", "steps_outside_area"),
    ("deadlocked at end", "deadlocked_at_end"),
    ("arrivals", "arrivals"),
)


def search_table(outs=(), out: Path | None = None) -> str:
    """The search (run into ``out``, default ``runs/docs/walls-search``; finished trials
    reused) as markdown: every candidate's scores, the rule's pick, whether the ``walled``
    variant is it, and the pick's means per world over the search seeds."""
    out = Path(out) if out is not None else ROOT / "runs/docs/walls-search"
    engine_trials, rows = trials()
    results = run_trials(engine_trials, out, quiet=True)
    table = scores(results, rows)
    pick = select(table)
    _, variant, setting = next(c for c in CANDIDATES if c[0] == pick)
    chosen = {**dict(VARIANTS[variant].options), **wall_keys(variant, setting)}
    same = chosen == dict(VARIANTS["walled"].options)
    lines = [
        "| candidate | every trial completed | clean | unsafe events / 1000 car-steps "
        "| deadlocked share | arrivals per car |",
        "|---|---|---|---:|---:|---:|",
    ]
    for name, r in table.iterrows():
        cells = (
            "yes" if r["completed"] else "no",
            "yes" if r["clean"] else "no",
            f"{r['unsafe_per_1000']:.3f}",
            f"{r['deadlocked_share']:.3f}",
            f"{r['arrivals_per_car']:.2f}",
        )
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += ["", f"The rule's pick: **{pick}**; the `walled` variant is it: "
              f"{'yes' if same else 'no'}.", ""]  # fmt: skip
    per = pd.DataFrame(rows).merge(results, on="trial", suffixes=("", "_run"))
    per = per[per["candidate"] == pick].groupby("world", sort=False)
    lines += [
        "| world (the pick, mean over seeds 100-102) | "
        + " | ".join(c for c, _ in PICK_COLUMNS)
        + " |",
        "|---|" + "---:|" * len(PICK_COLUMNS),
    ]
    for world, g in per:
        cells = [g[k].mean() if k in g else float("nan") for _, k in PICK_COLUMNS]
        lines.append(
            f"| {world} | " + " | ".join("n/a" if c != c else f"{c:.1f}" for c in cells) + " |"
        )
    return "\n".join(lines) + "\n"


def search_command(argv: list[str], module: str, table, rule: str) -> int:
    """``python -m MODULE OUT``: a search run into OUT, its table (``table(out=OUT)``),
    pick and rule printed."""
    if len(argv) != 1:
        print(f"usage: python -m {module} OUT", file=sys.stderr)
        return 2
    print(table(out=Path(argv[0])))
    print(rule)
    return 0


def main(argv: list[str]) -> int:
    """``python -m bridge.experiments.study_walls OUT``: the search, its table and pick."""
    return search_command(argv, "bridge.experiments.study_walls", search_table, RULE)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
