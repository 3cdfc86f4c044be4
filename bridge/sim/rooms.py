"""Benchmarks with walls (issue 30): worlds whose straight lines leave the area.

Each is a walled driving polygon (``WorldConfig.walls``), possibly with obstacles, and a
fixed layout whose cars leave at their destination, as the circle and the cross of
:mod:`bridge.sim.benchmarks` (model units: the paper's car 260 x 140, arrival radius 130):

- ``doorway``: two rooms of 2000 x 2000 joined by a doorway 280 wide (two car widths) and
  200 deep; 10 cars in each room, every one going to the mirror point in the other room,
  so the two streams meet in the doorway.
- ``l-square``: an L-shaped square, arms 1600 wide and 4000 long; 5 cars in each arm, each
  going to a point round the corner in the other arm (no destination is in sight).
- ``pillars``: a walled plaza of 4000 x 4000 with 3 x 3 square pillars of side 300, 1000
  apart; 12 cars on a circle of radius 1800 round the centre going to the antipodes, every
  straight path blocked by the central pillar.

The geometry and the layouts are fixed before any run; a seed changes only the learned
cars' networks. Run length: twice the free-flow time of the longest shortest path inside
the area (:func:`bridge.sim.benchmarks.steps_for` of that length).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bridge.core import libm
from bridge.core.config import WorldConfig
from bridge.sim.goals import router_of
from bridge.sim.layout import Layout

DOOR = 280.0  # two car widths
ROOM = 2000.0
WALL = 200.0  # the doorway's depth
ARM, LONG = 1600.0, 4000.0
PLAZA, PILLAR, PILLAR_GAP = 4000.0, 300.0, 1000.0


@dataclass(frozen=True)
class Walled:
    """A walled world: the driving polygon and its obstacles (model units).

    Attributes:
        polygon: ``((x, y), ...)`` the driving polygon, its boundary a wall.
        obstacles: polygons inside it.
    """

    polygon: tuple[tuple[float, float], ...]
    obstacles: tuple[tuple[tuple[float, float], ...], ...] = ()


def routes(walls: Walled, layout: Layout) -> list[np.ndarray]:
    """Each car's shortest path inside the walled world, start to destination, ``[k, 2]``
    (:meth:`bridge.core.routing.Router.path`; a straight line where nothing is in the way)."""
    world = WorldConfig(polygon=walls.polygon, obstacles=walls.obstacles, walls=True)
    route = router_of(world)
    pairs = zip(layout.r, layout.dest, strict=True)
    return [route.path(a, b) if route else np.stack((a, b)) for a, b in pairs]


def longest_route(walls: Walled, layout: Layout) -> float:
    """The longest of the layout's shortest paths inside the walled world, start to
    destination (model units)."""
    return max(float(np.sum(np.hypot(*np.diff(p, axis=0).T))) for p in routes(walls, layout))


def _points(a) -> tuple[tuple[float, float], ...]:
    return tuple((float(x), float(y)) for x, y in np.asarray(a, dtype=np.float64))


def doorway() -> tuple[Walled, Layout]:
    """Two rooms, a doorway between, 10 cars each way (module docstring)."""
    lo, hi = (ROOM - DOOR) / 2.0, (ROOM + DOOR) / 2.0
    right = ROOM + WALL
    width = 2.0 * ROOM + WALL
    polygon = _points(
        [
            (0, 0), (ROOM, 0), (ROOM, lo), (right, lo), (right, 0), (width, 0),
            (width, ROOM), (right, ROOM), (right, hi), (ROOM, hi), (ROOM, ROOM), (0, ROOM),
        ]
    )  # fmt: skip
    xs, ys = np.array([600.0, 1300.0]), np.linspace(400.0, 1600.0, 5)
    left = np.array([(x, y) for x in xs for y in ys])
    mirror = np.column_stack((width - left[:, 0], left[:, 1]))
    r = np.concatenate((left, mirror))
    dest = np.concatenate((mirror, left))
    heading = np.tile([[1.0, 0.0]], (10, 1))
    heading = np.concatenate((heading, -heading))
    return Walled(polygon), Layout(r, heading, dest, on_arrival="leave")


def l_square() -> tuple[Walled, Layout]:
    """An L-shaped square, 5 cars in each arm bound round the corner (module docstring)."""
    polygon = _points([(0, 0), (LONG, 0), (LONG, ARM), (ARM, ARM), (ARM, LONG), (0, LONG)])
    along = np.linspace(2600.0, 3600.0, 5)
    across = np.array([400.0, 1200.0, 800.0, 400.0, 1200.0])
    east = np.column_stack((along, across))  # in the east arm
    north = np.column_stack((across, along))  # in the north arm
    r = np.concatenate((east, north))
    dest = np.concatenate((north[::-1], east[::-1]))
    heading = np.concatenate((np.tile([[-1.0, 0.0]], (5, 1)), np.tile([[0.0, -1.0]], (5, 1))))
    return Walled(polygon), Layout(r, heading, dest, on_arrival="leave")


def pillars() -> tuple[Walled, Layout]:
    """A walled plaza with 3 x 3 pillars, 12 cars to the antipodes (module docstring)."""
    polygon = _points([(0, 0), (PLAZA, 0), (PLAZA, PLAZA), (0, PLAZA)])
    h = PILLAR / 2.0
    centres = [(c, d) for c in (1000.0, 2000.0, 3000.0) for d in (1000.0, 2000.0, 3000.0)]
    obstacles = tuple(
        _points([(x - h, y - h), (x + h, y - h), (x + h, y + h), (x - h, y + h)])
        for x, y in centres
    )
    centre = np.array([PLAZA / 2.0, PLAZA / 2.0])
    out = libm.unit(2.0 * np.pi * np.arange(12) / 12)
    layout = Layout(centre + 1800.0 * out, -out, centre - 1800.0 * out, on_arrival="leave")
    return Walled(polygon, obstacles), layout


def worlds() -> dict[str, tuple[str, Walled, Layout]]:
    """Every walled benchmark: ``name -> (description, walls, layout)``."""
    return {
        "doorway": ("two rooms joined by a doorway two cars wide, 10 cars each way, leave",)
        + doorway(),
        "l-square": ("an L-shaped square, 5 cars in each arm bound round the corner, leave",)
        + l_square(),
        "pillars": ("a walled plaza with 3 x 3 pillars, 12 cars to the antipodes, leave",)
        + pillars(),
    }
