"""The traffic-rule statistics of bridge.analysis.rules (RuleTest): synthetic passes tables whose
answers are computed here by hand (math only, no scipy). Which passes count:
test_encounters.py."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from bridge.analysis import rules as R


def table(sides_per_car: dict[str, str]) -> pd.DataFrame:
    """A passes table: car -> its sides in time order ("LLR" ...); car c's j-th pass at
    time 100 j + (index of c), so the passes interleave in time."""
    rows = []
    for c, (car, sides) in enumerate(sides_per_car.items()):
        for j, s in enumerate(sides):
            rows.append(
                {
                    "time": 100.0 * j + c,
                    "car": car,
                    "other": "x",
                    "side": {"L": "left", "R": "right"}[s],
                }
            )
    return pd.DataFrame(rows)


def expected_majority(n: int) -> float:
    """E[max(K, n - K)] / n for K ~ Binomial(n, 1/2), by enumeration."""
    return sum(max(k, n - k) * math.comb(n, k) for k in range(n + 1)) / 2**n / n


def test_a_population_that_all_keeps_left():
    r = R.rule_test(table({f"c{i}": "L" * 10 for i in range(10)}))
    assert (r.passes, r.cars, r.df) == (100, 10, 10)
    assert r.share_left == 1.0 and r.majority_share == 1.0
    assert r.majority_expected == pytest.approx(expected_majority(10))  # 0.6230...
    assert r.chi2 == pytest.approx(10 * (20 - 10) ** 2 / 10)  # = 100
    assert r.p_sim == pytest.approx(1 / (R.RULE_SIMULATIONS + 1))  # no draw reaches 100
    assert r.p_population == pytest.approx(2 * 0.5**100)  # exact two-sided binomial
    assert math.isnan(r.trend_z)  # the share never varies: no trend to test
    assert (r.share_left_early, r.share_left_late) == (1.0, 1.0)


def test_balanced_coin_flips_show_no_rule():
    r = R.rule_test(table({f"c{i}": "LRRLLRLRRL" for i in range(10)}))  # 5 L, 5 R each
    assert r.chi2 == 0.0 and r.majority_share == 0.5
    assert r.p_sim == 1.0  # every draw is >= 0 (ties count)
    assert r.p_population == pytest.approx(1.0)


def test_half_left_handed_half_right_handed():
    cars = {f"l{i}": "L" * 10 for i in range(10)} | {f"r{i}": "R" * 10 for i in range(10)}
    r = R.rule_test(table(cars))
    assert r.chi2 == pytest.approx(200.0) and r.df == 20
    assert r.p_sim == pytest.approx(1 / (R.RULE_SIMULATIONS + 1))  # each car has a rule ...
    assert r.share_left == 0.5 and r.p_population == pytest.approx(1.0)  # ... but not one
    assert r.majority_share == 1.0


def test_simulated_p_of_one_car_matches_the_exact_one():
    # one car, 2 passes, both left: X² = (4 - 2)² / 2 = 2; P(X² >= 2) = P(K in {0, 2}) = 1/2
    r = R.rule_test(table({"a": "LL"}))
    assert r.chi2 == pytest.approx(2.0)
    assert r.p_sim == pytest.approx(0.5, abs=0.015)  # 10^4 draws: sd 0.005
    assert r.p_chi2 == pytest.approx(math.erfc(1.0))  # chi2(1).sf(x) = erfc(sqrt(x / 2))
    assert R.rule_test(table({"a": "LL"})).p_sim == r.p_sim  # deterministic


def test_coin_flip_populations_reject_at_the_nominal_rate():
    rng = np.random.default_rng(7)
    p = []
    for _ in range(100):
        sides = {f"c{i}": "".join(rng.choice(["L", "R"], size=8)) for i in range(20)}
        p.append(R.rule_test(table(sides), simulations=2000).p_sim)
    p = np.array(p)
    # under the null p is uniform: 5 % below 0.05 (100 tables: 0-12 by a wide margin)
    assert (p < 0.05).sum() <= 12
    assert 0.35 < np.median(p) < 0.65


def test_majority_expectation_by_hand():
    # n = 2: max is 2, 1, 2 with weights 1/4, 1/2, 1/4; n = 3: 3, 2, 2, 3 over 8
    np.testing.assert_allclose(R.majority_expectation([1, 2, 3]), [1.0, 1.5, 18 / 8])


def test_trend_of_a_population_converging_on_left():
    # times 0..3, sides R R L L: t̄ = 1.5, Σ x (t - t̄) = 0.5 + 1.5 = 2, p̄ = 1/2,
    # Σ (t - t̄)² = 5, z = 2 / sqrt(1/4 * 5)
    z, p = R.cochran_armitage(np.array([0, 0, 1, 1], bool), np.arange(4.0))
    assert z == pytest.approx(2 / math.sqrt(1.25))
    assert p == pytest.approx(math.erfc(z / math.sqrt(2)))
    z, _ = R.cochran_armitage(np.array([1, 1, 0, 0], bool), np.arange(4.0))
    assert z == pytest.approx(-2 / math.sqrt(1.25))  # converging on right: negative
    # a whole population: coin flips early, all left late
    r = R.rule_test(table({f"c{i}": "LRLRLR" + "L" * 6 for i in range(10)}))
    assert r.trend_z > 0 and r.trend_p < 1e-3
    assert r.share_left_early == 0.5 and r.share_left_late == 1.0
