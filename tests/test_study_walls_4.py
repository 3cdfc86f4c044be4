"""The study's round 4: its trials and its rule, on made-up results (the rule is fixed
before the numbers, so it is tested on tables whose pick is known by construction)."""

import pandas as pd
import pytest

from bridge.core.variants import VARIANTS
from bridge.experiments import study_walls_3 as R3
from bridge.experiments import study_walls_4 as W

NAMES = [c for c, _ in W.CANDIDATES]
REFS = [label for label, _ in W.REFERENCES]


def test_trials_are_every_candidate_and_orca_routed_both_ways():
    trials, rows = W.trials()
    assert len(rows) == len(trials) == (len(NAMES) + 2) * 3 * len(W.SEEDS)
    assert len({t.name for t in trials}) == len(trials)
    earlier = {*range(5), *range(100, 103), *range(200, 212), *range(300, 310)}
    assert set(W.SEEDS).isdisjoint(earlier | {*range(500, 506), *range(600, 606)})
    by_name = {t.name: t for t in trials}
    for r in rows:
        keys = by_name[r["trial"]].keys
        assert (keys["seed"], keys["preset"]) == (r["seed"], r["world"])
        assert ("policy" in keys) == (r["candidate"] in REFS)
        held = r["candidate"] not in ("walled", "orca")
        assert keys["route_hold"] == (260.0 if held else 0.0), r
    walled = dict(VARIANTS["walled"].options)
    assert dict(W.CANDIDATES[0][1]) == walled
    assert dict(W.CANDIDATES[1][1]) == {**walled, "route_hold": 260.0}
    keys = dict(W.CANDIDATES)["lambda-x2/hold"]
    assert keys["lambda1"] == keys["lambda2"] == 6e7 and keys["wall_lambda1"] == 7.5e6
    keys = dict(W.CANDIDATES)["extent-70/lambda-x2/3/hold"]
    assert keys["extent"] == 70.0 and keys["lambda1"] == pytest.approx(2e7)
    assert len(set(NAMES)) == len(NAMES) == 7


def test_the_earlier_rounds_keep_the_routing_they_ran_with():
    """The walled worlds route with a hold by default now; rounds 2 and 3 rerun as they
    ran, without one."""
    from bridge.experiments import study_walls as R2

    for trials in (R2.trials()[0], R3.trials()[0]):
        assert {t.keys["route_hold"] for t in trials} == {0.0}


def _results(trials, rows, arrivals):
    """Made-up engine rows: ``arrivals(candidate, world, seed)``, 12 cars, no wall contact,
    collisions after spawn only for ``walled/hold``."""
    label = {r["trial"]: r for r in rows}
    out = []
    for t in trials:
        r = label[t.name]
        out.append(
            {
                "trial": t.name,
                "status": "completed",
                "n": 12,
                "particle_steps": 2000,
                "collision_events_after_spawn": 4 if r["candidate"] == "walled/hold" else 0,
                "wall_contact_events": 0.0,
                "steps_outside_area": 0.0,
                "arrivals": arrivals(r["candidate"], r["world"], r["seed"]),
                "deadlocked_at_end": 0,
            }
        )
    return pd.DataFrame(out)


def test_the_target_is_the_better_of_orca_s_two_routings():
    trials, rows = W.trials()
    base = {"doorway": 0, "l-square": 1, "pillars": 12}

    def arrivals(cand, world, seed):
        # ORCA with hold 0 short among the pillars on one seed, with the hold in the L
        if cand == "orca" and world == "pillars" and seed == 700:
            return 11
        if cand == "orca/hold" and world == "l-square":
            return 0
        if cand == "walled" and world == "pillars" and seed == 700:
            return 11  # as ORCA with hold 0: not as ORCA's best
        return base[world] + (cand not in REFS and world == "l-square") * 9

    table = R3.scores(_results(trials, rows, arrivals), rows, W.CANDIDATES, tuple(REFS))
    assert list(table.index) == [*NAMES, *REFS]
    assert table.loc["orca", "arrivals pillars"] == pytest.approx(11.9)
    assert table.loc["orca/hold", "arrivals l-square"] == 0.0
    assert not table.loc["walled", "meets"]  # 11.9 < max(11.9, 12.0)
    assert table.loc[NAMES[1:], "meets"].all()
    assert table.loc["walled/hold", "collisions_per_1000"] == pytest.approx(2.0)
    # walled/hold meets first in the order but collides; the next clean one is the pick
    assert R3.select(table, W.CANDIDATES) == "lambda-x2/hold"


def test_no_candidate_meeting_the_target_leaves_no_pick():
    trials, rows = W.trials()

    def arrivals(cand, world, seed):
        return {"doorway": 0, "l-square": 1, "pillars": 12 if cand in REFS else 11}[world]

    table = R3.scores(_results(trials, rows, arrivals), rows, W.CANDIDATES, tuple(REFS))
    assert R3.select(table, W.CANDIDATES) is None
    text = R3.render(table, None, len(W.SEEDS), tuple(REFS), "`walled` with hold 0 stays")
    assert "none (no candidate meets the target; `walled` with hold 0 stays)" in text
    assert text.count("(reference)") == 2


def test_routed_is_the_pick_and_the_walled_worlds_hold_its_hold():
    """The rule picked extent-70/lambda-x2/3/hold (scenarios/README.md, round 4):
    ``routed`` is its model keys, the walled presets its hold."""
    from bridge.sim.presets import BENCHMARKS, WALLED_ROUTE_HOLD

    pick = dict(dict(W.CANDIDATES)["extent-70/lambda-x2/3/hold"])
    assert pick.pop("route_hold") == W.HOLD == WALLED_ROUTE_HOLD
    assert dict(VARIANTS["routed"].options) == pick
    assert {BENCHMARKS[w].route_hold for w in ("doorway", "l-square", "pillars")} == {W.HOLD}
