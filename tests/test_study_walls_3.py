"""The study's round 3: its trials and its rule, on made-up results (the rule is fixed
before the numbers, so it is tested on tables whose pick is known by construction)."""

import pandas as pd
import pytest

from bridge.core.variants import VARIANTS
from bridge.experiments import study_walls_3 as W

NAMES = [c for c, _ in W.CANDIDATES]


def test_trials_are_every_candidate_and_orca_on_the_walled_worlds_and_seeds():
    trials, rows = W.trials()
    assert len(rows) == len(trials) == (len(W.CANDIDATES) + 1) * 3 * len(W.SEEDS)
    assert len({t.name for t in trials}) == len(trials)
    assert set(W.SEEDS).isdisjoint({0, 1, 2, 3, 4, *range(100, 103), *range(200, 212)})
    by_name = {t.name: t for t in trials}
    for r in rows:
        keys = by_name[r["trial"]].keys
        assert (keys["seed"], keys["preset"]) == (r["seed"], r["world"])
        assert ("policy" in keys) == (r["candidate"] == "orca")
    assert dict(W.CANDIDATES[0][1]) == dict(VARIANTS["walled"].options)
    keys = dict(W.CANDIDATES)["extent-105/lambda-x1/2"]
    assert keys["extent"] == 105.0 and keys["lambda1"] == keys["lambda2"] == 1.5e7
    assert keys["wall_lambda1"] == 1.5e7 / 8 and keys["wall_extent"] == 70.0
    assert len(NAMES) == 10 and len(set(NAMES)) == 10


def _table(**cols) -> pd.DataFrame:
    n = len(NAMES) + 1
    base = {
        "completed": [True] * n,
        "clean": [True] * n,
        "meets": [False] * n,
        "collisions_per_1000": [1.0] * n,
        "all_home": [5] * n,
    }
    base.update(cols)
    return pd.DataFrame(base, index=[*NAMES, "orca"])


def test_only_a_clean_complete_candidate_that_meets_the_target_can_win():
    assert W.select(_table()) is None
    meets = [False, True, True, True] + [False] * 7
    t = _table(
        meets=meets,
        completed=[True, False] + [True] * 9,
        clean=[True, True, False] + [True] * 8,
        collisions_per_1000=[0.0, 0.0, 0.0, 5.0] + [0.0] * 7,
    )
    assert W.select(t) == NAMES[3]


def test_the_fewest_collisions_win_then_all_home_then_the_order():
    t = _table(meets=[True] * 11, collisions_per_1000=[3, 2, 1, 1, 1] + [4] * 6)
    assert W.select(t) == NAMES[2]
    t = _table(
        meets=[True] * 11, collisions_per_1000=[3, 2, 1, 1, 1] + [4] * 6, all_home=[5] * 3 + [9] * 8
    )
    assert W.select(t) == NAMES[3]
    # orca (collision-free, all home) is the reference, never the pick
    t = _table(meets=[True] * 11, collisions_per_1000=[1.0] * 10 + [0.0])
    assert W.select(t) == NAMES[0]


def test_scores_read_the_engine_s_rows():
    trials, rows = W.trials()
    # made up: ORCA brings 12 home among the pillars, 1 in the L, 0 in the doorway;
    # candidate k brings k home in each world, touches a wall only when k == 7
    res = []
    label = {r["trial"]: r for r in rows}
    for t in trials:
        r = label[t.name]
        k = NAMES.index(r["candidate"]) if r["candidate"] in NAMES else None
        if k is None:
            arr = {"doorway": 0, "l-square": 1, "pillars": 12}[r["world"]]
        else:
            arr = k + (3 if r["world"] == "pillars" and r["seed"] == 300 else 0)
        res.append(
            {
                "trial": t.name,
                "status": "completed",
                "n": 12,
                "particle_steps": 2000,
                "collision_events_after_spawn": 2 if k == 1 else 0,
                "wall_contact_events": 1.0 if k == 7 and r["seed"] == 301 else 0.0,
                "steps_outside_area": 0.0,
                "arrivals": arr,
                "deadlocked_at_end": 1 if k == 9 and r["world"] != "doorway" else 0,
            }
        )
    table = W.scores(pd.DataFrame(res), rows)
    assert list(table.index) == [*NAMES, "orca"]
    assert table.loc["orca", "arrivals pillars"] == 12.0
    assert table.loc[NAMES[9], "arrivals pillars"] == pytest.approx(9 + 3 / 10)
    assert table.loc[NAMES[1], "collisions_per_1000"] == pytest.approx(1.0)
    assert table.loc[NAMES[9], "all_home"] == 1 and table.loc["orca", "all_home"] == 10
    # pillars only: 12 - 9 short on nine seeds, none on the tenth; one deadlocked a run
    assert table.loc[NAMES[9], "short"] == 27 and table.loc[NAMES[9], "stuck"] == 10
    assert table.loc["orca", "short"] == table.loc["orca", "stuck"] == 0
    assert not table.loc[NAMES[7], "clean"] and table["clean"].sum() == 10
    # 9 + 0.3 < 12 among the pillars: nobody meets ORCA there
    assert not table.loc[NAMES, "meets"].any()
    assert W.select(table) is None
