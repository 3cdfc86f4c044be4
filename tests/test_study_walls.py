"""The study's round 2: its trials and its rule, on made-up results (the rule is fixed
before the numbers, so it is tested on tables whose pick is known by construction)."""

import pandas as pd
import pytest

from bridge.core.variants import VARIANTS
from bridge.experiments import study_walls as W


def test_trials_cover_every_candidate_world_and_seed_and_share_the_unwalled_runs():
    trials, rows = W.trials()
    assert len(rows) == len(W.CANDIDATES) * len(W.WORLDS) * len(W.SEEDS)
    walled = [w for w, (_, on) in W.WORLDS.items() if on]
    assert sorted(walled) == ["doorway", "l-square", "pillars"]
    variants = {v for _, v, _ in W.CANDIDATES}
    expected = len(W.SEEDS) * (
        len(variants) * (len(W.WORLDS) - len(walled)) + len(W.CANDIDATES) * len(walled)
    )
    assert len(trials) == expected
    by_name = {t.name: t for t in trials}
    for r in rows:
        keys = by_name[r["trial"]].keys
        assert keys["seed"] == r["seed"]
        has_wall_keys = "wall_lambda1" in keys
        setting = r["candidate"].split("/", 1)[1]
        walled_kind = W.WORLDS[r["world"]][1] and W.WALL_SETTINGS[setting] is not None
        assert has_wall_keys == walled_kind


def _table(**cols) -> pd.DataFrame:
    names = [c for c, _, _ in W.CANDIDATES]
    base = {
        "completed": [True] * len(names),
        "clean": [False] * len(names),
        "unsafe_per_1000": [1.0] * len(names),
        "deadlocked_share": [0.5] * len(names),
        "arrivals_per_car": [1.0] * len(names),
    }
    for k, v in cols.items():
        base[k] = v
    return pd.DataFrame(base, index=names)


def test_a_clean_candidate_wins_by_its_deadlocked_share():
    t = _table(
        clean=[False, True, False, True] + [False] * 11,
        deadlocked_share=[0.0, 0.4, 0.0, 0.2] + [0.0] * 11,
        unsafe_per_1000=[0.0] * 15,
    )
    assert W.select(t) == W.CANDIDATES[3][0]


def test_ties_among_clean_go_to_arrivals_then_order():
    t = _table(
        clean=[True] * 15, deadlocked_share=[0.1] * 15, arrivals_per_car=[1, 2, 2] + [1] * 12
    )
    assert W.select(t) == W.CANDIDATES[1][0]


def test_without_a_clean_candidate_the_rank_sum_decides():
    # ranks by unsafe: 1, 2, 3, ...; by deadlock: 15, 1, 2, 14, 13, ... -> sums 16, 3, 5, ...
    t = _table(
        unsafe_per_1000=[0.1 * (k + 1) for k in range(15)],
        deadlocked_share=[0.99, 0.01, 0.02] + [0.9 - 0.01 * k for k in range(12)],
    )
    assert W.select(t) == W.CANDIDATES[1][0]


def test_a_candidate_with_a_failed_trial_never_wins():
    t = _table(
        completed=[False] + [True] * 14,
        clean=[True] + [False] * 14,
    )
    assert W.select(t) != W.CANDIDATES[0][0]
    with pytest.raises(ValueError):
        W.select(_table(completed=[False] * 15))


def test_scores_read_the_engine_s_rows():
    trials, rows = W.trials()
    res = []
    for t in trials:
        res.append(
            {
                "trial": t.name,
                "status": "completed",
                "n": 10,
                "particle_steps": 1000,
                "collision_events_after_spawn": 1,
                "wall_contact_events": 1.0 if "wall_lambda1" in t.keys else None,
                "steps_outside_area": 0.0,
                "deadlocked_at_end": 5,
                "arrivals": 20,
            }
        )
    table = W.scores(pd.DataFrame(res), rows)
    walled, worlds = 3, len(W.WORLDS)
    kind = W.CANDIDATES[1][0]  # a wall-kind candidate: one more unsafe event where walled
    assert table.loc[kind, "unsafe_per_1000"] == pytest.approx((worlds + walled) / worlds)
    assert table.loc[W.CANDIDATES[0][0], "unsafe_per_1000"] == pytest.approx(1.0)
    assert (table["deadlocked_share"] == 0.5).all() and (table["arrivals_per_car"] == 2).all()
    assert not table["clean"].any() and table["completed"].all()


def test_the_walled_variant_is_the_pick_s_settings():
    # the search's pick (scenarios/README.md, *walls-search*) named as a variant
    pick = dict(VARIANTS["lasting"].options) | W.wall_keys("lasting", "wall-1/8")
    assert dict(VARIANTS["walled"].options) == pick
    assert pick["wall_lambda1"] == 3e7 / 8 and pick["wall_extent"] == 70.0


@pytest.mark.parametrize(
    "path, settings, seeds",
    [
        ("scenarios/sweeps/pillars-probe.toml", 9, range(200, 212)),
        ("scenarios/sweeps/pillars-probe-2.toml", 8, range(500, 506)),
    ],
)
def test_the_pillars_probe_s_reference_row_is_the_walled_variant(path, settings, seeds):
    # the probes spell `walled` out key by key (a variant locks its keys, so the other
    # rows could not start from it): that row must be the variant, and no other
    from bridge.experiments import spec as S

    trials = S.expand(S.load_spec(path))
    model = {}
    for t in trials:
        m = S.kinematic_options(t.keys, t.name).config.model
        assert model.setdefault(t.labels["setting"], m) == m  # the seed changes no model key
    named = S.kinematic_options({"variant": "walled", "preset": "pillars"}, "v").config.model
    assert model["walled"] == named
    assert len(model) == settings and sum(m == named for m in model.values()) == 1
    assert {t.keys["seed"] for t in trials} == set(seeds)
    assert {t.keys["steps"] for t in trials} == {W.WORLDS["pillars"][0]["steps"]}
