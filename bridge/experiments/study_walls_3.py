"""The study, round 3 (issue 30): a setting near ``walled`` that meets the walled worlds'
target, chosen by a rule fixed before any of its runs.

Round 2 (:mod:`bridge.experiments.study_walls`) picked ``walled`` over every benchmark
world. On the evaluation's seeds it has no step outside and no wall contact in the
doorway, the L-shaped square and the pillars, but fewer arrivals than ORCA among the
pillars (11.6 against 12.0); the pillars probe (``scenarios/sweeps/pillars-probe.toml``,
seeds 200-211) found no single change that brings every car home in every run: a larger
passing distance removes collisions and slows the cars past the run's end, a smaller one
collides more. This round searches the two together: the car's extent (35, 70, 105 model
units: a quarter, a half and three quarters of the car's width) against its λ (1/2, 2/3
and 1 times ``walled``'s 3e7), the wall kind kept at 1/8 of the car's λ with extent 70 as
in ``walled``, everything else ``walled``'s. ``walled`` itself is the first candidate.

The worlds are the three walled ones (the issue's target is theirs), on seeds 300-309:
disjoint from round 2's search (100-102), the probe (200-211) and the evaluation (0-4).
ORCA runs the same worlds and seeds, as the target's reference. The rule is :data:`RULE`
(:func:`select`).

``python -m bridge.experiments.study_walls_3 OUT`` runs the search on the sweep engine
(Ray; finished trials in OUT are reused) and prints the table and the pick.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd

from bridge.core.variants import VARIANTS
from bridge.experiments import compare
from bridge.experiments.docs import ROOT
from bridge.experiments.spec import Trial, resolve_trial_keys, trial_name
from bridge.experiments.study_walls import WALLED, search_command
from bridge.experiments.sweep import run_trials
from bridge.sim.presets import BENCHMARKS

SEEDS = tuple(range(300, 310))
REFERENCE = "orca"
#: routing with no hold (the walled worlds' own is round 4's pick), as this round ran
UNHELD = (("route_hold", 0.0),)
#: the car's extent (model units) and its λ as a factor of ``walled``'s
EXTENTS = (35.0, 70.0, 105.0)
LAMBDA_FACTORS = (0.5, 2 / 3, 1.0)
RULE = (
    "Over the walled worlds (doorway, l-square, pillars) and seeds 300-309: a candidate "
    "qualifies when every trial completed (none diverged, failed or timed out) and no trial "
    "has a wall contact event or a learner-step outside the area. A qualifying candidate "
    "meets the target when in each of the three worlds its mean arrivals are at least "
    "ORCA's over the same seeds. Among the candidates that meet the target, the pick has "
    "the fewest mean collision events after spawn per 1000 car-steps over all its trials "
    "(ties: more pillars runs with every car home, then the earlier candidate). If none "
    "meets the target there is no pick, and `walled` stays the walled worlds' variant."
)


def candidate_keys(extent: float | None, factor: float) -> dict:
    """``walled``'s keys with the car's extent (None: ``walled``'s own) and both car λ
    times ``factor``, the wall kind's λ kept at 1/8 of the car's."""
    keys = dict(VARIANTS["walled"].options)
    lam = factor * keys["lambda1"]
    keys.update(lambda1=lam, lambda2=lam, wall_lambda1=lam / 8, wall_lambda2=lam / 8)
    if extent is not None:
        keys["extent"] = extent
    return keys


def _label(extent: float, factor: float) -> str:
    return f"extent-{extent:g}/lambda-x{'1/2' if factor == 0.5 else '2/3' if factor < 1 else '1'}"


#: (name, keys), in the order ties read: ``walled`` first
CANDIDATES: tuple[tuple[str, dict], ...] = (
    ("walled", candidate_keys(None, 1.0)),
    *((_label(e, f), candidate_keys(e, f)) for e in EXTENTS for f in LAMBDA_FACTORS),
)


def trials(
    seeds=SEEDS, candidates=CANDIDATES, references=((REFERENCE, UNHELD),), where="study-walls-3"
) -> tuple[list[Trial], list[dict]]:
    """The engine's trials, every candidate's and the references' (``(label, sets)``:
    ORCA with :attr:`bridge.experiments.compare.Trial.sets`), and one label row per
    (candidate or reference, world, seed) naming its trial. A candidate's keys may hold
    world keys (``route_hold``) beside the model's; without one it routes with hold 0."""
    out, rows = [], []
    for cand, keys in candidates:
        for world in WALLED:
            for seed in seeds:
                run = {"route_hold": 0.0, **keys, "preset": world}
                run["steps"] = BENCHMARKS[world].steps
                run.update(seed=seed, evaluate=True, trace_every=100)
                _, run_keys, resolved = resolve_trial_keys(run, f"{where} {cand}")
                labels = {"world": world, "candidate": cand}
                name = trial_name({**run_keys, **labels}, None, ("world", "seed"))
                out.append(Trial(name, run_keys, None, resolved, labels))
                rows.append({"candidate": cand, "world": world, "seed": seed, "trial": name})
    for label, sets in references:
        for world in WALLED:
            for seed in seeds:
                t = compare.engine_trial(compare.Trial(REFERENCE, world, seed, sets=sets))
                out.append(t)
                rows.append({"candidate": label, "world": world, "seed": seed, "trial": t.name})
    return out, rows


def scores(
    results: pd.DataFrame, rows: list[dict], candidates=CANDIDATES, references=(REFERENCE,)
) -> pd.DataFrame:
    """Per candidate (``candidates`` order, then the ``references``): ``completed``,
    ``clean`` (no wall contact, no step outside), ``meets`` (mean arrivals in every world
    at least the best of the references' means there), mean
    ``collisions_per_1000`` (after spawn), ``all_home`` (pillars runs with every car
    home), ``short`` and ``stuck`` (over the pillars runs: cars not home at the end, and
    cars deadlocked then; reported, not in the rule) and the mean ``arrivals`` per world
    (one column each, ``arrivals <world>``)."""
    r = results.set_index("trial")
    t = pd.DataFrame(rows).merge(r, left_on="trial", right_index=True, suffixes=("", "_run"))
    wall = t.get("wall_contact_events", pd.Series(0.0, index=t.index)).fillna(0.0)
    outside = t.get("steps_outside_area", pd.Series(0.0, index=t.index)).fillna(0.0)
    arrivals = t["arrivals"].astype(float)
    t = t.assign(
        ok=t["status"] == "completed",
        clean=(wall == 0) & (outside == 0),
        per_1000=1000.0
        * t["collision_events_after_spawn"].astype(float)
        / t["particle_steps"].astype(float),
        home=(t["world"] == "pillars") & (arrivals == t["n"].astype(float)),
        short=(t["world"] == "pillars") * (t["n"].astype(float) - arrivals),
        stuck=(t["world"] == "pillars") * t["deadlocked_at_end"].astype(float),
        arrivals=arrivals,
    )
    mean = t.pivot_table(index="candidate", columns="world", values="arrivals", aggfunc="mean")
    g = t.groupby("candidate", sort=False)
    out = pd.DataFrame(
        {
            "completed": g["ok"].all(),
            "clean": g["clean"].all(),
            "collisions_per_1000": g["per_1000"].mean(),
            "all_home": g["home"].sum().astype(int),
            "short": g["short"].sum().astype(int),
            "stuck": g["stuck"].sum().astype(int),
        }
    )
    for world in WALLED:
        out[f"arrivals {world}"] = mean[world]
    reference = out.loc[list(references), [f"arrivals {w}" for w in WALLED]].max()
    out["meets"] = (out[[f"arrivals {w}" for w in WALLED]] >= reference).all(axis=1)
    return out.reindex([c for c, _ in candidates] + list(references))


def select(table: pd.DataFrame, candidates=CANDIDATES) -> str | None:
    """:data:`RULE` applied to :func:`scores`' table: the chosen candidate, or None."""
    order = {c: k for k, (c, _) in enumerate(candidates)}
    t = table.loc[[c for c in table.index if c in order]].copy()
    t = t[t["completed"] & t["clean"] & t["meets"]]
    if t.empty:
        return None
    t["order"] = [order[c] for c in t.index]
    best = t.sort_values(
        ["collisions_per_1000", "all_home", "order"], ascending=[True, False, True]
    )
    return str(best.index[0])


def search_table(outs=(), out: Path | None = None) -> str:
    """The search (run into ``out``, default ``runs/docs/walls-search-3``; finished trials
    reused) as markdown: every candidate's scores beside ORCA's, and the rule's pick."""
    out = Path(out) if out is not None else ROOT / "runs/docs/walls-search-3"
    engine_trials, rows = trials()
    table = scores(run_trials(engine_trials, out, quiet=True), rows)
    return render(table, select(table), len(SEEDS), (REFERENCE,), "`walled` stays")


def render(table: pd.DataFrame, pick: str | None, n_seeds: int, references, stays: str) -> str:
    """:func:`scores`' table and the pick as markdown (``stays``: what holds without one)."""
    worlds = " | ".join(f"arrivals, {w}" for w in WALLED)
    lines = [
        f"| candidate | every trial completed | no wall contact, no step outside | {worlds} "
        f"| meets the target | collision events after spawn / 1000 car-steps "
        f"| pillars runs with all home (of {n_seeds}) | pillars cars not home, deadlocked |",
        "|---|---|---|" + "---:|" * len(WALLED) + "---|---:|---:|---:|",
    ]
    for name, r in table.iterrows():
        yes = lambda b: "yes" if b else "no"  # noqa: E731
        cells = [yes(r["completed"]), yes(r["clean"])]
        cells += [f"{r[f'arrivals {w}']:.1f}" for w in WALLED]
        ref = name in references
        cells += ["(reference)" if ref else yes(r["meets"]), f"{r['collisions_per_1000']:.3f}"]
        cells += [str(int(r["all_home"])), f"{int(r['short'])}, {int(r['stuck'])}"]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    said = f"**{pick}**" if pick else f"none (no candidate meets the target; {stays})"
    lines += ["", f"The rule's pick: {said}."]
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    """``python -m bridge.experiments.study_walls_3 OUT``: the search, its table and pick."""
    return search_command(argv, "bridge.experiments.study_walls_3", search_table, RULE)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
