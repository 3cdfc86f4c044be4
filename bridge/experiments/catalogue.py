"""The named choices the commands offer: what ``bridge compare --policies`` and
``--scenarios`` and ``bridge reproduce --variants`` take, with their defaults.

They sit below the commands that run them, so the command line can list them in its
``--help`` without importing the sweep engine. A learned-model variant is named once, in
:mod:`bridge.core.variants`; the settings here take its options from there.
"""

from __future__ import annotations

from bridge.core.variants import VARIANTS
from bridge.sim.presets import BENCHMARKS

# -- bridge compare --------------------------------------------------------------------

COMPARE_POLICIES = "learned,stabilised,orca,social-force,collision-free-speed,straight"
COMPARE_SCENARIOS = "polygon,head-on,three-way,circle-12,circle-24"
#: the encounter presets compare runs with every car leaving at its first destination
LEAVING_PRESETS = ("alone", "head-on", "three-way")


def compare_scenarios() -> list[str]:
    """Every scenario ``bridge compare`` knows: the paper's world, the leaving encounter
    presets, the benchmarks."""
    return ["polygon", *LEAVING_PRESETS, *BENCHMARKS]


# -- bridge reproduce ------------------------------------------------------------------


def variant_keys(name: str) -> dict:
    """A learned-model variant's options as ``bridge kinematic`` keys."""
    return dict(VARIANTS[name].options)


#: one-at-a-time settings round the paper's (elman, lambda 1e6, order 1), as ``bridge
#: kinematic`` keys
ONE_AT_A_TIME: dict[str, dict] = {
    "paper": {},
    "sync": {"recurrence": "sync"},
    "settle-2": {"recurrence": "settle-2"},
    "lambda-1e7": {"lambda1": 1e7, "lambda2": 1e7},
    "order-0": {"order": 0},
    "stabilised": variant_keys("stabilised"),
}
#: the settings the seed-averaged Fig. 2 shows side by side
BAND_SETTINGS = ("paper", "stabilised")


def full_grid() -> dict[str, dict]:
    """recurrence x lambda x order (12 settings) plus the stabilised variant.

    The paper's own cell (elman, lambda 1e6, order 1) is named ``paper``, so that the
    seed-averaged figure shows it beside the stabilised variant.
    """
    out = {}
    for rec in ("elman", "sync", "settle-2"):
        for lam, text in ((1e6, "1e6"), (1e7, "1e7")):
            for order in (1, 0):
                name = f"{rec}/lambda-{text}/order-{order}"
                if name == "elman/lambda-1e6/order-1":
                    name = "paper"
                out[name] = {"recurrence": rec, "lambda1": lam, "lambda2": lam, "order": order}
    out["stabilised"] = variant_keys("stabilised")
    return out
