"""The study, round 4 (issue 30): the routing's hold and the passing distance together,
chosen by a rule fixed before any of its runs.

Round 3 (:mod:`bridge.experiments.study_walls_3`) found no setting near ``walled`` that
brings as many cars home among the pillars as ORCA. The third pillars probe
(``scenarios/sweeps/pillars-probe-3.toml``, seeds 600-605) found why the cars left short
turn back and forth: the router takes the shortest path's first corner every step, and
where two ways round a pillar are about equally long a push flips it. With a hold
(``route_hold``, :meth:`bridge.core.routing.Router.choose`) ``walled`` brought every car
home in every probe run, and grazed the oncoming cars round the central pillar (about 140
collision events after spawn a run). A probe chooses nothing; this round does. Its
candidates: ``walled`` with the routing every earlier table used (hold 0), and with a
hold of 260 (one car length; 130 and 520 gave the same runs in the probe) ``walled`` and
five settings that keep the cars further apart: the car's λ twice ``walled``'s, and
round 3's four settings with no collision after spawn (extent 35 at ``walled``'s λ,
extent 70 at 2/3 and 1 of it, extent 105 at 1/2), the wall kind kept at 1/8 of the car's
λ with extent 70.

The worlds are the three walled ones, on seeds 700-709: disjoint from round 2's search
(100-102), the probes' (200-211, 500-505, 600-605), round 3's (300-309) and the
evaluation's (0-4). ORCA runs the same worlds and seeds with hold 0 and with hold 260; the
target is the better of the two in each world. The rule is :data:`RULE`
(:func:`bridge.experiments.study_walls_3.select`).

``python -m bridge.experiments.study_walls_4 OUT`` runs the search on the sweep engine
(Ray; finished trials in OUT are reused) and prints the table and the pick.
"""

from __future__ import annotations

import sys
from pathlib import Path

from bridge.experiments import study_walls_3 as round3
from bridge.experiments.docs import ROOT
from bridge.experiments.study_walls import search_command
from bridge.experiments.sweep import run_trials

SEEDS = tuple(range(700, 710))
#: the hold the candidates route with (model units: one car length)
HOLD = 260.0
RULE = (
    "Over the walled worlds (doorway, l-square, pillars) and seeds 700-709: a candidate "
    "qualifies when every trial completed (none diverged, failed or timed out) and no trial "
    "has a wall contact event or a learner-step outside the area. A qualifying candidate "
    "meets the target when in each of the three worlds its mean arrivals are at least "
    "ORCA's, ORCA's being the larger of its means with hold 0 and with hold 260 over the "
    "same seeds. Among the candidates that meet the target, the pick has the fewest mean "
    "collision events after spawn per 1000 car-steps over all its trials (ties: more "
    "pillars runs with every car home, then the earlier candidate). If none meets the "
    "target there is no pick: `walled` with hold 0 stays. What a pick changes, fixed with "
    "the rule: a pick with a hold makes 260 the hold the three walled benchmark worlds "
    "route every policy with by default; a pick whose model keys are not `walled`'s is "
    "named `routed`; the evaluation (compare-walls, every policy, seeds 0-4) is rerun "
    "with it and replaces the old table."
)


def _held(keys: dict) -> dict:
    return {**keys, "route_hold": HOLD}


#: (name, keys), in the order ties read: ``walled`` with hold 0 first
CANDIDATES: tuple[tuple[str, dict], ...] = (
    ("walled", round3.candidate_keys(None, 1.0)),
    ("walled/hold", _held(round3.candidate_keys(None, 1.0))),
    ("lambda-x2/hold", _held(round3.candidate_keys(None, 2.0))),
    ("extent-35/lambda-x1/hold", _held(round3.candidate_keys(35.0, 1.0))),
    ("extent-70/lambda-x2/3/hold", _held(round3.candidate_keys(70.0, 2 / 3))),
    ("extent-70/lambda-x1/hold", _held(round3.candidate_keys(70.0, 1.0))),
    ("extent-105/lambda-x1/2/hold", _held(round3.candidate_keys(105.0, 0.5))),
)
#: (label, ``compare --set`` items): ORCA as the target, routed both ways
REFERENCES = (("orca", round3.UNHELD), ("orca/hold", (("route_hold", HOLD),)))


def trials(seeds=SEEDS):
    """:func:`bridge.experiments.study_walls_3.trials` of this round's candidates and
    references."""
    return round3.trials(seeds, CANDIDATES, REFERENCES, "study-walls-4")


def search_table(outs=(), out: Path | None = None) -> str:
    """The search (run into ``out``, default ``runs/docs/walls-search-4``; finished trials
    reused) as markdown: every candidate's scores beside ORCA's, and the rule's pick."""
    out = Path(out) if out is not None else ROOT / "runs/docs/walls-search-4"
    engine_trials, rows = trials()
    labels = tuple(label for label, _ in REFERENCES)
    table = round3.scores(run_trials(engine_trials, out, quiet=True), rows, CANDIDATES, labels)
    pick = round3.select(table, CANDIDATES)
    return round3.render(table, pick, len(SEEDS), labels, "`walled` with hold 0 stays")


def main(argv: list[str]) -> int:
    """``python -m bridge.experiments.study_walls_4 OUT``: the search, its table and pick."""
    return search_command(argv, "bridge.experiments.study_walls_4", search_table, RULE)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
