"""The driving polygon: uniform sampling of destinations and non-overlapping spawns.

The polygon does not confine particles (MODEL.md); it only says where spawns and
destinations are drawn. Any simple polygon works, not only squares.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from bridge.core.errors import ConfigError

MAX_REJECTIONS = 100_000
NOT_INSIDE = "could not sample a point inside the driving polygon"


@dataclass(frozen=True)
class Polygon:
    """A simple polygon.

    Attributes:
        vertices: ``[k, 2]`` in order (either orientation), k >= 3, model units.
    """

    vertices: np.ndarray

    @staticmethod
    def from_points(points, what: str = "polygon") -> Polygon:
        """Validate and build; raises ConfigError naming ``what`` when degenerate."""
        v = np.asarray(points, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != 2 or len(v) < 3:
            raise ConfigError(f"{what} needs at least 3 points, got {len(v)}")
        if len(v) > 3 and np.allclose(v[0], v[-1]):
            v = v[:-1]  # SUMO closes shapes by repeating the first point
        if not np.all(np.isfinite(v)):
            raise ConfigError(f"{what} has non-finite coordinates")
        poly = Polygon(v)
        if not poly.area > 0:
            raise ConfigError(f"{what} has zero area")
        return poly

    @property
    def signed_area(self) -> float:
        """The shoelace sum: positive when the vertices run counter-clockwise."""
        x, y = self.vertices[:, 0], self.vertices[:, 1]
        return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))

    @property
    def area(self) -> float:
        return abs(self.signed_area)

    @functools.cached_property
    def _edges(self) -> tuple[np.ndarray, ...]:
        """``(x0, y0, x1 - x0, y1 - y0, y1)``, each ``[1, k]``: edge i runs from vertex i
        to vertex i + 1 (worked out once, not per call: arrivals test one point a call)."""
        x0, y0 = self.vertices[:, 0][None], self.vertices[:, 1][None]
        x1, y1 = np.roll(x0, -1, axis=1), np.roll(y0, -1, axis=1)
        return x0, y0, x1 - x0, y1 - y0, y1

    @functools.cached_property
    def _box(self) -> tuple[np.ndarray, np.ndarray]:
        """The bounding box's corners ``([2] lowest, [2] highest)``."""
        return self.vertices.min(0), self.vertices.max(0)

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Even-odd rule. ``points [p, 2]`` -> ``[p]`` bool."""
        return even_odd(points, self._edges)

    def in_box(self, u: np.ndarray) -> np.ndarray:
        """Points of the bounding box from unit coordinates ``u [..., 2]`` in [0, 1)."""
        lo, hi = self._box
        return lo + (hi - lo) * u

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        """One point uniform in the polygon (rejection from the bounding box): ``[2]``."""
        return sample_inside(self, rng)


def sample_inside(shape, rng: np.random.Generator) -> np.ndarray:
    """One point uniform in ``shape`` (anything with ``in_box`` and ``contains``: a
    :class:`Polygon`, an :class:`~bridge.core.area.Area`), by rejection from its bounding
    box, two doubles of ``rng`` per candidate: ``[2]``."""
    for _ in range(MAX_REJECTIONS):
        p = shape.in_box(rng.random(2))
        if shape.contains(p[None])[0]:
            return p
    raise ConfigError(NOT_INSIDE)


CHUNK = 1 << 16  # points tested at once against every edge (a [chunk, edges] array)


def even_odd(points: np.ndarray, edges: tuple[np.ndarray, ...]) -> np.ndarray:
    """Whether each point is enclosed by an odd number of the edges' rings (the even-odd
    rule): ``points [p, 2]`` -> ``[p]`` bool.

    Args:
        edges: ``(x0, y0, x1 - x0, y1 - y0, y1)``, each ``[1, e]``, edge i from vertex
            (x0, y0) to (x1, y1); any number of closed rings one after another.
    """
    x0, y0, dx, dy, y1 = edges
    out = np.empty(len(points), bool)
    for at in range(0, len(points), CHUNK):
        px, py = points[at : at + CHUNK, 0][:, None], points[at : at + CHUNK, 1][:, None]
        straddles = (y0 > py) != (y1 > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_cross = x0 + (py - y0) * dx / dy
        out[at : at + CHUNK] = (straddles & (px < x_cross)).sum(1) % 2 == 1
    return out


class SpawnGrid:
    """Occupied positions hashed into cells of side ``clearance``, so that the clearance
    check of a candidate looks at 9 cells instead of every car (spawning 10^4 cars)."""

    def __init__(self, occupied: np.ndarray, clearance: float) -> None:
        self.clearance = clearance
        self.cells: dict[tuple[int, int], list[np.ndarray]] = {}
        for p in np.asarray(occupied, dtype=np.float64).reshape(-1, 2):
            self.add(p)

    def _key(self, p: np.ndarray) -> tuple[int, int]:
        c = self.clearance if self.clearance > 0 else 1.0
        return int(np.floor(p[0] / c)), int(np.floor(p[1] / c))

    def add(self, p: np.ndarray) -> None:
        self.cells.setdefault(self._key(p), []).append(p)

    def clear_of(self, p: np.ndarray) -> bool:
        """No occupied position closer than the clearance (same test as a full scan)."""
        kx, ky = self._key(p)
        near = [
            q
            for dx in (-1, 0, 1)
            for dy in (-1, 0, 1)
            for q in self.cells.get((kx + dx, ky + dy), ())
        ]
        return not near or np.min(np.hypot(*(np.array(near) - p).T)) >= self.clearance


def draw_spawn(polygon: Polygon, rng: np.random.Generator, grid: SpawnGrid) -> np.ndarray:
    """A spawn position uniform in the polygon, at least the grid's clearance from every
    position in it; the position is added to the grid.

    Returns:
        ``[2]``.

    Raises:
        ConfigError: when the polygon is too crowded to place one more car.
    """
    for _ in range(MAX_REJECTIONS):
        p = polygon.sample(rng)
        if grid.clear_of(p):
            grid.add(p)
            return p
    raise _crowded(grid)


def _crowded(grid: SpawnGrid) -> ConfigError:
    n = sum(len(v) for v in grid.cells.values())
    return ConfigError(
        f"no spawn position at least {grid.clearance:g} from {n} others: "
        "the polygon is too small for this many cars"
    )


_TURN = 2.0 * np.pi


def draw_heading(rng: np.random.Generator) -> np.ndarray:
    """A unit vector of angle uniform in [0, 2 pi): ``[2]``."""
    return _unit(rng.uniform(0.0, _TURN))


def _unit(angle: float) -> np.ndarray:
    return np.array([math.cos(angle), math.sin(angle)])


def draw_spawns(
    polygon: Polygon, rng: np.random.Generator, grid: SpawnGrid, count: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``count`` cars' spawn, heading and destination, each car's in that order: the numbers
    of :func:`draw_spawn`, :func:`draw_heading` and :meth:`Polygon.sample` called one car
    after the other, and the stream left where they leave it.

    Each of those calls takes one double of the stream per coordinate or angle
    (``Generator.random``, ``uniform``). So the doubles are drawn ahead in blocks, every
    candidate point a block can make is tested against the polygon at once (spawning 10^5
    cars tests ~2.3 * 10^5 points), and the walk through them takes what the calls would
    have taken. At the end the stream is reset and advanced by exactly the doubles used.

    Returns:
        ``(spawns [count, 2], headings [count, 2], destinations [count, 2])``.

    Raises:
        ConfigError: as :func:`draw_spawn` and :meth:`Polygon.sample` do.
    """
    start = rng.bit_generator.state
    doubles, inside, points = np.zeros(0), np.zeros(0, bool), np.zeros((0, 2))
    used = 0

    def fetch(k: int) -> None:
        """Doubles up to ``used + k`` at hand, with the candidate starting at each."""
        nonlocal doubles, inside, points
        if used + k <= len(doubles) - 1:  # (the candidate at i needs doubles i and i + 1)
            return
        doubles = np.concatenate((doubles, rng.random(max(len(doubles), 4 * count + 64))))
        # the candidate starting at each double (as Polygon.sample makes it from two)
        points = polygon.in_box(np.stack((doubles[:-1], doubles[1:]), axis=1))
        inside = polygon.contains(points)

    def sample() -> np.ndarray:
        nonlocal used
        for _ in range(MAX_REJECTIONS):
            fetch(2)
            at, used = used, used + 2
            if inside[at]:
                return points[at].copy()
        raise ConfigError(NOT_INSIDE)

    pos, head, dest = np.empty((count, 2)), np.empty((count, 2)), np.empty((count, 2))
    for c in range(count):
        for _ in range(MAX_REJECTIONS):
            p = sample()
            if grid.clear_of(p):
                grid.add(p)
                break
        else:
            raise _crowded(grid)
        pos[c] = p
        fetch(1)
        head[c] = _unit(0.0 + _TURN * float(doubles[used]))  # as Generator.uniform(0, 2 pi)
        used += 1
        dest[c] = sample()
    rng.bit_generator.state = start
    rng.random(used)
    return pos, head, dest
