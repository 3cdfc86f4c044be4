"""Benchmarks from the crowd-simulation literature as layouts (:class:`~bridge.sim.layout.Layout`),
run like the encounter presets (``--preset NAME``, ``bridge compare --scenarios NAME``;
:data:`bridge.sim.presets.BENCHMARKS` makes them presets).

- ``circle-12``, ``circle-24``: RVO2's Circle example. N cars evenly on a circle round the
  world's centre (radius 1500 for 12, 2500 for 24, model units), each heading for the
  antipodal point; a car that arrives leaves. The measure is the time until all have
  arrived, against the free-flow time (diameter less the arrival radius, at cruising
  speed). Every car meets every other near the centre at once: the densest symmetric
  conflict, where ORCA is known to stall.
- ``cross-2x5``: two platoons of 5 cars in columns 500 apart (the first 900 before the
  crossing point) meet at right angles in the centre; each car's goal is 1200 beyond the
  crossing point, where it leaves. Why this one: it is the traffic case (an unsignalled
  intersection of two streams) that neither the circle nor the head-on presets contain,
  and it is asymmetric, so a policy cannot pass it by symmetry alone.

The geometry is fixed; a seed changes only the learned cars' networks (the deterministic
baselines give the same run for every seed). Steps: twice the free-flow time of the
longest trip (a run stops early once every car has left).
"""

from __future__ import annotations

import math

import numpy as np

from bridge.core import libm
from bridge.policies.base import CRUISE
from bridge.sim.layout import Layout

ARRIVAL = 130.0  # the paper's arrival radius (WorldConfig default)
SLACK = 2.0


def steps_for(longest: float) -> int:
    """A run length for a layout whose longest trip is ``longest`` (model units): twice the
    free-flow time at cruising speed, less the arrival radius (steps of eps = 1)."""
    return int(math.ceil(SLACK * (longest - ARRIVAL) / CRUISE))


def circle(n: int, radius: float, centre: np.ndarray) -> Layout:
    """``n`` cars on a circle of ``radius`` round ``centre`` ``[2]``, facing it, each going
    to the antipodal point and leaving there."""
    a = 2.0 * np.pi * np.arange(n) / n
    out = libm.unit(a)
    return Layout(centre + radius * out, -out, centre - radius * out, on_arrival="leave")


def cross(
    centre: np.ndarray, k: int = 5, gap: float = 500.0, start: float = 900.0, beyond: float = 1200.0
) -> Layout:
    """Platoon A from the west heading east, platoon B from the south heading north, each
    car ``start + gap * i`` before the crossing point ``centre`` ``[2]``; goals ``beyond``
    past it; leave."""
    i = np.arange(k, dtype=np.float64)
    d = start + gap * i
    ra = np.stack((centre[0] - d, np.full(k, centre[1])), 1)
    rb = np.stack((np.full(k, centre[0]), centre[1] - d), 1)
    ga = np.stack((np.full(k, centre[0] + beyond), np.full(k, centre[1])), 1)
    gb = np.stack((np.full(k, centre[0]), np.full(k, centre[1] + beyond)), 1)
    east, north = np.tile([1.0, 0.0], (k, 1)), np.tile([0.0, 1.0], (k, 1))
    return Layout(
        np.concatenate((ra, rb)),
        np.concatenate((east, north)),
        np.concatenate((ga, gb)),
        on_arrival="leave",
    )


def layouts(centre: np.ndarray) -> dict[str, tuple[str, Layout]]:
    """Every benchmark round ``centre`` ``[2]``: ``name -> (description, layout)``."""
    return {
        "circle-12": (
            "RVO2's Circle: 12 cars on radius 1500 to the antipodes, leave",
            circle(12, 1500.0, centre),
        ),
        "circle-24": (
            "RVO2's Circle: 24 cars on radius 2500 to the antipodes, leave",
            circle(24, 2500.0, centre),
        ),
        "cross-2x5": ("two platoons of 5 crossing at right angles, leave", cross(centre)),
    }
