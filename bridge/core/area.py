"""The driving area: the driving polygon less its obstacles, and its walls as segments.

An :class:`Area` speaks :class:`~bridge.core.world.Polygon`'s sampling protocol
(``contains``, ``in_box``, ``sample``), so spawns and destinations drawn in it never lie
inside an obstacle, and with no obstacle it draws exactly what the polygon draws (the same
doubles of the world stream, the same points). Walls are segments ``[w, 4]`` rows
``(x0, y0, x1, y1)`` in model units: every edge of every obstacle and, with
``WorldConfig.walls``, every edge of the driving polygon.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import numpy as np

from bridge.core.config import WorldConfig
from bridge.core.errors import ConfigError
from bridge.core.world import Polygon, even_odd, sample_inside


def wall_distance(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Each point's distance to the nearest segment: ``[p, 2]``, ``[w, 4]`` -> ``[p]``."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 1, 2)
    a, b = segments[None, :, :2], segments[None, :, 2:]
    d = b - a
    dd = np.maximum((d * d).sum(2), 1e-300)
    t = np.clip(((p - a) * d).sum(2) / dd, 0.0, 1.0)
    gap = p - (a + t[..., None] * d)
    return np.sqrt((gap * gap).sum(2)).min(1)


def edges(vertices: np.ndarray) -> np.ndarray:
    """A closed polygon's edges as segments: ``[k, 2]`` vertices -> ``[k, 4]``."""
    v = np.asarray(vertices, dtype=np.float64)
    return np.concatenate((v, np.roll(v, -1, axis=0)), axis=1)


@dataclass(frozen=True)
class Area:
    """The driving polygon with holes.

    Attributes:
        outer: the driving polygon.
        holes: the obstacles, each a polygon inside ``outer``.
        walled: the outer boundary is a wall (``WorldConfig.walls``).
        keep: a point closer than this to a wall is not in the area (model units): where
            spawns and destinations are drawn (:meth:`keeping`); 0 for the area itself.
    """

    outer: Polygon
    holes: tuple[Polygon, ...] = ()
    walled: bool = False
    keep: float = 0.0

    @staticmethod
    def of(world: WorldConfig, names: tuple[str, ...] | None = None) -> Area:
        """The area of a world config.

        Args:
            world: its ``vertices``, ``obstacles`` and ``walls``.
            names: how messages name each obstacle (default ``obstacle <k>``, k from 0).

        Raises:
            ConfigError: naming an obstacle that is degenerate, crosses itself, does not
                lie inside the driving polygon or overlaps another (see :func:`check_holes`).
        """
        outer = Polygon.from_points(world.vertices, "driving polygon")
        if names is None:
            names = tuple(f"obstacle {k}" for k in range(len(world.obstacles)))
        holes = tuple(
            Polygon.from_points(ob, n) for ob, n in zip(world.obstacles, names, strict=True)
        )
        check_holes(outer, holes, names)
        return Area(outer, holes, world.walls)

    @property
    def vertices(self) -> np.ndarray:
        """The outer polygon's vertices ``[k, 2]``."""
        return self.outer.vertices

    @property
    def area(self) -> float:
        """The walkable area (holes taken out; they must not overlap each other)."""
        return self.outer.area - sum(h.area for h in self.holes)

    @functools.cached_property
    def segments(self) -> np.ndarray:
        """Every wall ``[w, 4]``: the outer edges when walled, then each hole's edges."""
        parts = [edges(self.outer.vertices)] if self.walled else []
        parts += [edges(h.vertices) for h in self.holes]
        return np.concatenate(parts) if parts else np.zeros((0, 4))

    @functools.cached_property
    def rings(self) -> tuple[np.ndarray, ...]:
        """Every ring's edges at once as ``(x0, y0, x1 - x0, y1 - y0, y1)``, each ``[1, e]``
        (edge i from vertex i to i + 1 of its ring), for the even-odd rule."""
        e = np.concatenate([edges(self.outer.vertices), *(edges(h.vertices) for h in self.holes)])
        x0, y0, x1, y1 = (c[None] for c in e.T)
        return x0, y0, x1 - x0, y1 - y0, y1

    def keeping(self, distance: float) -> Area:
        """The same area less every point within ``distance`` of a wall."""
        return dataclasses.replace(self, keep=float(distance))

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Inside the outer polygon, inside no hole and at least :attr:`keep` from every
        wall: ``points [p, 2]`` -> ``[p]`` bool."""
        inside = self._inside(points)
        if self.keep > 0.0 and len(self.segments) and len(points):
            inside &= wall_distance(points, self.segments) >= self.keep
        return inside

    def _inside(self, points: np.ndarray) -> np.ndarray:
        if not self.holes:
            return self.outer.contains(points)
        # The holes lie inside the outer polygon and overlap no other: a point is in the
        # area exactly when an odd number of rings enclose it (the outer one, no hole).
        return even_odd(points, self.rings)

    def in_box(self, u: np.ndarray) -> np.ndarray:
        """Points of the outer polygon's bounding box from unit coordinates ``u``."""
        return self.outer.in_box(u)

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        """One point uniform in the area (rejection from the bounding box): ``[2]``."""
        return sample_inside(self, rng)


def check_holes(outer: Polygon, holes: tuple[Polygon, ...], names: tuple[str, ...]) -> None:
    """Refuse obstacles that cannot be holes of the driving area.

    An obstacle must be a simple polygon lying in the driving polygon (its boundary may
    touch the driving polygon's: a wall built against the boundary), and no two obstacles
    may share interior points (they may touch). Otherwise :attr:`Area.area` and the walls
    would count the same ground twice.

    Raises:
        ConfigError: naming the first obstacle at fault.
    """
    if not holes:
        return
    import shapely  # only here: the paper's world has no obstacle to check

    shell = shapely.Polygon(outer.vertices)
    if not shapely.is_valid(shell):  # (covers below needs a valid shell)
        raise ConfigError("the driving polygon crosses itself: give a simple polygon")
    shapes = [shapely.Polygon(h.vertices) for h in holes]
    for name, shape in zip(names, shapes, strict=True):
        if not shapely.is_valid(shape):
            raise ConfigError(f"{name} crosses itself: give a simple polygon")
        if not shell.covers(shape):
            raise ConfigError(f"{name} does not lie inside the driving polygon")
    for i, j in zip(*np.triu_indices(len(shapes), 1), strict=True):
        if shapes[i].relate_pattern(shapes[j], "T********"):  # the interiors meet
            raise ConfigError(f"{names[i]} overlaps {names[j]}: obstacles must not overlap")
