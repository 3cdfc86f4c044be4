"""Contacts of bodies with walls, and steps outside the driving area: the walls' metrics.

A body is a rectangle of its length along its heading and its width across (as in
:mod:`bridge.model.contacts`); a wall is a segment ``(x0, y0, x1, y1)`` of
:attr:`bridge.core.area.Area.segments`. A rectangle touches a wall when the segment meets
the rectangle's interior: the separating-axis test on the rectangle's two axes and the
segment's normal finds none that separates them (a segment that only touches the
rectangle's edge or corner is no contact, as two cars that only touch do not collide).
"""

from __future__ import annotations

import numpy as np

from bridge.core.area import Area


def rectangles_touch_walls(
    centres: np.ndarray, headings: np.ndarray, length, width, segments: np.ndarray
) -> np.ndarray:
    """Separating-axis test of every rectangle against every segment.

    Args:
        centres: ``[n, 2]``; headings: ``[n, 2]`` unit vectors (the length axis).
        length, width: scalars or ``[n]`` (model units).
        segments: ``[w, 4]`` rows ``(x0, y0, x1, y1)``.

    Returns:
        ``[n, w]`` bool: the segment meets the rectangle's interior.
    """
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    h = np.asarray(headings, dtype=np.float64).reshape(-1, 2)
    s = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
    half_l = 0.5 * np.broadcast_to(np.asarray(length, dtype=np.float64), (len(c),))[:, None]
    half_w = 0.5 * np.broadcast_to(np.asarray(width, dtype=np.float64), (len(c),))[:, None]
    hx, hy = h[:, 0:1], h[:, 1:2]  # [n, 1]; the width axis is (-hy, hx)
    x0, y0 = s[None, :, 0] - c[:, 0:1], s[None, :, 1] - c[:, 1:2]  # [n, w], centre at 0
    x1, y1 = s[None, :, 2] - c[:, 0:1], s[None, :, 3] - c[:, 1:2]
    touch = np.ones((len(c), len(s)), bool)
    for ax, ay, half in ((hx, hy, half_l), (-hy, hx, half_w)):  # the rectangle's axes
        a0, a1 = x0 * ax + y0 * ay, x1 * ax + y1 * ay
        touch &= (np.minimum(a0, a1) < half) & (np.maximum(a0, a1) > -half)
    dx, dy = s[:, 2] - s[:, 0], s[:, 3] - s[:, 1]
    norm = np.hypot(dx, dy)
    point = norm == 0  # a zero-length segment: the rectangle's axes decide alone
    nx = np.where(point, 0.0, -dy / np.where(point, 1.0, norm))[None]  # the segment's normal
    ny = np.where(point, 0.0, dx / np.where(point, 1.0, norm))[None]
    reach = half_l * np.abs(hx * nx + hy * ny) + half_w * np.abs(hx * ny - hy * nx)
    touch &= point[None] | (np.abs(x0 * nx + y0 * ny) < reach)
    return touch


class WallContacts:
    """The walls' tallies of a run, step by step.

    Counts ``wall_contact_events`` (a body that starts to touch a wall: it touched none the
    step before), ``wall_contact_steps`` (body-steps touching at least one wall) and
    ``steps_outside_area`` (body-steps whose centre the area does not contain: outside the
    driving polygon or inside an obstacle).

    Args:
        area: the driving area; its :attr:`~bridge.core.area.Area.segments` are the walls
            (none: no contact is ever counted, steps outside still are).
    """

    def __init__(self, area: Area) -> None:
        self.area = area
        self.segments = area.segments
        self.events = 0
        self.steps = 0
        self.outside = 0
        self.touching: set = set()

    def update(self, ids, r: np.ndarray, heading: np.ndarray, length, width) -> np.ndarray:
        """Count one step of the bodies ``ids [n]`` (ints or strings).

        Args:
            ids: ``[n]`` the bodies (learners) measured this step.
            r, heading: ``[n, 2]`` centres and unit headings (model units).
            length, width: scalars or ``[n]``.

        Returns:
            ``[n]`` bool: which of them touch a wall now.
        """
        ids = np.asarray(ids).tolist()
        r = np.asarray(r, dtype=np.float64).reshape(-1, 2)
        if len(self.segments) and len(ids):
            now = rectangles_touch_walls(r, heading, length, width, self.segments).any(1)
        else:
            now = np.zeros(len(ids), bool)
        touching = {i for i, t in zip(ids, now, strict=True) if t}
        self.events += len(touching - self.touching)
        self.steps += len(touching)
        self.outside += int((~self.area.contains(r)).sum()) if len(ids) else 0
        self.touching = touching
        return now

    def summary(self) -> dict[str, int]:
        """The three tallies so far."""
        return {
            "wall_contact_events": self.events,
            "wall_contact_steps": self.steps,
            "steps_outside_area": self.outside,
        }

    def state(self) -> dict:
        """JSON-able: the tallies and the bodies touching a wall at the last step."""
        return {
            **self.summary(),
            "touching": sorted(self.touching, key=lambda i: (str(type(i)), i)),
        }

    def restore(self, state: dict) -> None:
        """Take up the tallies of :meth:`state` (a checkpoint's), to go on counting."""
        self.events = int(state["wall_contact_events"])
        self.steps = int(state["wall_contact_steps"])
        self.outside = int(state["steps_outside_area"])
        self.touching = set(state["touching"])
