"""The traffic rule: do cars keep to one side, and does the population agree on one?

Statistics of a passes table (:func:`bridge.analysis.encounters.passes`: every pass within reach
counts, not only close ones): per car, the passes on its majority side against
Binomial(n_i, 1/2) (a chi-square across cars with its exact null distribution by
simulation), the population's share of left passes against 1/2 and its trend over time
(Cochran–Armitage). See :class:`RuleTest`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

RULE_SIMULATIONS = 10000  # draws of the Monte Carlo null distribution
RULE_SEED = 0  # its generator's seed: the p-value is a deterministic function of the table


def majority_expectation(n) -> np.ndarray:
    """``E[max(K, n − K)]`` for ``K ~ Binomial(n, 1/2)``, per entry of ``n`` (``[c]``)."""
    from scipy.stats import binom

    n = np.atleast_1d(np.asarray(n, dtype=np.int64))
    out = np.zeros(len(n))
    for i, m in enumerate(n):
        k = np.arange(m + 1)
        out[i] = float((np.maximum(k, m - k) * binom.pmf(k, m, 0.5)).sum())
    return out


def cochran_armitage(left: np.ndarray, time: np.ndarray) -> tuple[float, float]:
    """Cochran–Armitage test for a linear trend of a share over time.

    ``z = Σ x_i (t_i − t̄) / sqrt(p̄ (1 − p̄) Σ (t_i − t̄)²)`` over passes ``i`` (x_i = 1
    for left), two-sided normal p-value. The score test of the slope of a logistic
    regression of the side on time.

    Args:
        left: ``[m]`` bool, the pass kept left; time: ``[m]`` its time.

    Returns:
        ``(z, p)``; NaNs when the share or the time does not vary.
    """
    from scipy.stats import norm

    x = np.asarray(left, dtype=np.float64)
    t = np.asarray(time, dtype=np.float64)
    if len(x) < 2:
        return math.nan, math.nan
    p, dt = x.mean(), t - t.mean()
    var = p * (1.0 - p) * float((dt * dt).sum())
    if var <= 0.0:
        return math.nan, math.nan
    z = float((x * dt).sum()) / math.sqrt(var)
    return z, float(2.0 * norm.sf(abs(z)))


@dataclass(frozen=True)
class RuleTest:
    """Does each car keep to one side, and does the population agree on one?

    Null hypothesis "no rule": every pass of every car is a fair coin, independently.
    Per car ``i``: ``n_i`` passes, ``k_i`` of them left. Across cars, the chosen test is
    the chi-square of the per-car counts against Binomial(n_i, 1/2),
    ``X² = Σ_i (2 k_i − n_i)² / n_i`` (each car's two-cell Pearson statistic, summed),
    with its exact null distribution by simulation (``p_sim``: RULE_SIMULATIONS draws of
    every k_i ~ Binomial(n_i, 1/2), ``(1 + #{X²_sim >= X²}) / (1 + draws)``) and the
    asymptotic chi-square p-value with one degree of freedom per car (``p_chi2``; poor for
    cars with few passes). A rule of each car's own (left- or right-handed) and a common
    rule both make X² large; ``p_population`` (exact two-sided binomial test of all left
    passes against 1/2) and the trend (Cochran–Armitage of left passes on time, positive
    z: more left later) tell a common rule, or a population converging on one.

    The two cars of one encounter, and the passes of one car, are not independent under
    the model (a head-on pair that goes straight reads the same side for both), so the
    p-values are those of the stated null, not of the dynamics.

    Attributes:
        passes: car-passes counted (see :func:`bridge.analysis.encounters.passes`); cars: cars with
            at least one.
        share_left: left passes / passes.
        majority_share: Σ_i max(k_i, n_i − k_i) / Σ_i n_i, the share of passes on each
            car's majority side; majority_expected: its expectation under the null.
        chi2, df, p_chi2, p_sim: the test across cars.
        p_population: binomial test of the total left count against 1/2.
        share_left_early, share_left_late: share of left passes in the first and the last
            third of the passes (by time).
        trend_z, trend_p: Cochran–Armitage trend of left passes over time.
    """

    passes: int
    cars: int
    share_left: float
    majority_share: float
    majority_expected: float
    chi2: float
    df: int
    p_chi2: float
    p_sim: float
    p_population: float
    share_left_early: float
    share_left_late: float
    trend_z: float
    trend_p: float

    def metrics(self) -> dict:
        """The fields as ``rule_*`` metrics (see :data:`bridge.analysis.runs.METRIC_LABELS`)."""
        return {f"rule_{f.name}": getattr(self, f.name) for f in dataclasses.fields(self)}


def rule_test(
    table: pd.DataFrame, simulations: int = RULE_SIMULATIONS, seed: int = RULE_SEED
) -> RuleTest:
    """:class:`RuleTest` of a passes table (:func:`bridge.analysis.encounters.passes`: ``time, car,
    side``)."""
    from scipy.stats import binomtest, chi2

    t = table.sort_values("time", kind="stable")
    left = (t["side"] == "left").to_numpy()
    m = len(t)
    counts = pd.crosstab(t["car"], t["side"]).reindex(columns=["left", "right"], fill_value=0)
    k = counts["left"].to_numpy(np.int64)
    n = k + counts["right"].to_numpy(np.int64)
    nan = math.nan
    if m == 0:
        return RuleTest(0, 0, nan, nan, nan, nan, 0, nan, nan, nan, nan, nan, nan, nan)
    x2 = float(((2 * k - n) ** 2 / n).sum())
    rng = np.random.default_rng(seed)
    hits, block = 0, max(1, 2**20 // len(n))  # draws per block: memory bounded for many cars
    for start in range(0, simulations, block):
        ks = rng.binomial(n, 0.5, size=(min(block, simulations - start), len(n)))
        sims = ((2 * ks - n) ** 2 / n).sum(1)
        # X² is a sum of rationals: compare with a tolerance, so a tie counts as >=
        hits += int((sims >= x2 * (1.0 - 1e-12) - 1e-12).sum())
    third = max(1, m // 3)
    z, p_trend = cochran_armitage(left, t["time"].to_numpy())
    return RuleTest(
        passes=m,
        cars=len(n),
        share_left=float(left.mean()),
        majority_share=float(np.maximum(k, n - k).sum() / n.sum()),
        majority_expected=float(majority_expectation(n).sum() / n.sum()),
        chi2=x2,
        df=len(n),
        p_chi2=float(chi2.sf(x2, len(n))),
        p_sim=(1 + hits) / (1 + simulations),
        p_population=float(binomtest(int(left.sum()), m, 0.5).pvalue),
        share_left_early=float(left[:third].mean()),
        share_left_late=float(left[-third:].mean()),
        trend_z=z,
        trend_p=p_trend,
    )
