"""The study, round 2 (issue 30): a learned variant for worlds with walls, chosen by a rule
fixed before any of its runs.

Round 1 (:mod:`bridge.experiments.study`) chose ``safe`` on the paper's world by
collisions alone; it never collides after spawn but leaves cars stuck where streams cross.
This round scores collisions *and* the deadlocked share, over every benchmark world: the
paper's (N = 50, side 5000, 3000 steps), the same at twice the density (N = 100), the
circles, the cross, and the walled doorway, L-shaped square and pillars
(:mod:`bridge.sim.rooms`).

The candidates (:data:`CANDIDATES`) are the three named variants, each with the walls felt
as its cars (the ``wall_*`` kind left to the car's own) or with a wall kind of its own: λ
eight times the car's (the distance where a wall's φ1 reaches 1 doubles) and an extent of
half the car's width (the gap then runs from the car's side, not its centre). The search
seeds are 100-102, disjoint from the evaluation's 0-4. The rule is :data:`RULE`
(:func:`select`).

``python -m bridge.experiments.study_walls OUT`` runs the search on the sweep engine (Ray;
finished trials in OUT are reused) and prints the table and the pick.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd

from bridge.core.config import ModelConfig
from bridge.core.variants import VARIANTS
from bridge.experiments.spec import Trial, resolve_trial_keys, trial_name
from bridge.experiments.sweep import run_trials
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
WALL_SETTINGS = ("as-car", "wall-kind")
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
    eight times the variant's and an extent of half the paper car's width."""
    if setting == "as-car":
        return {}
    m = VARIANTS[variant].apply(ModelConfig())
    return {"wall_lambda1": 8 * m.lambda1, "wall_lambda2": 8 * m.lambda2, "wall_extent": 70.0}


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
    cars = table["learners"].astype(float)
    wall = table.get("wall_contact_events", pd.Series(0.0, index=table.index)).fillna(0.0)
    outside = table.get("steps_outside_area", pd.Series(0.0, index=table.index)).fillna(0.0)
    unsafe = table["collision_events_after_spawn"].astype(float) + wall
    steps = table["learner_steps"].astype(float)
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


def main(argv: list[str]) -> int:
    """``python -m bridge.experiments.study_walls OUT``: the search, its table and pick."""
    if len(argv) != 1:
        print("usage: python -m bridge.experiments.study_walls OUT", file=sys.stderr)
        return 2
    out = Path(argv[0])
    engine_trials, rows = trials()
    results = run_trials(engine_trials, out)
    table = scores(results, rows)
    pd.DataFrame(rows).to_csv(out / "labels.csv", index=False)
    with pd.option_context("display.width", 200, "display.max_columns", 10):
        print(table.round(4).to_string())
    pick = select(table)
    print(f"pick: {pick}")
    print(RULE)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
