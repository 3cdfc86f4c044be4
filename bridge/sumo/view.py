"""What ``bridge run --gui`` draws in ``sumo-gui``: the view fitted to the driving polygon,
each learner in its own colour, its destination a disk of the arrival radius in that
colour.

Every call goes through the API the backend hands in (traci, the same calls as libsumo);
nothing here imports either, and the backend turns their exceptions into its own.
"""

from __future__ import annotations

import math

import numpy as np

DEST_SHAPE_TYPE = "bridge.destination"
DEST_SHAPE_PREFIX = "dest:"
#: learner colours (tab10), each learner's destination disk drawn in its colour
PALETTE = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
)
#: the colour of a destination whose learner got none
UNCOLOURED = (255, 0, 0, 255)
DISK_CORNERS = 16  # a destination disk is drawn as a regular polygon of so many corners
DISK_LAYER = 5  # above the roads


class GuiView:
    """The learners' colours and the destination disks drawn so far."""

    def __init__(self) -> None:
        self.colour: dict[str, tuple[int, int, int, int]] = {}
        self.shown: dict[str, tuple[float, float]] = {}  # id -> its disk's centre (m)

    def fit(self, api, polygon_m) -> None:
        """Show the driving polygon (``((x, y), ...)`` m) with a margin in every view."""
        xy = np.array(polygon_m, dtype=np.float64)
        lo, hi = xy.min(0), xy.max(0)
        pad = 0.05 * float((hi - lo).max())
        for view in api.gui.getIDList():
            api.gui.setBoundary(view, lo[0] - pad, lo[1] - pad, hi[0] + pad, hi[1] + pad)

    def paint(self, api, ids) -> None:
        """Give newly placed learners the next colours of :data:`PALETTE`."""
        for vid in ids:
            colour = (*PALETTE[len(self.colour) % len(PALETTE)], 255)
            self.colour[vid] = colour
            api.vehicle.setColor(vid, colour)

    def show(self, api, ids, dest_m: np.ndarray, radius_m: float) -> None:
        """Draw each learner's destination as a disk of ``radius_m`` in its colour; move
        redrawn ones, drop those of learners gone.

        Args:
            ids: ``[n]`` the learners.
            dest_m: ``[n, 2]`` their destinations, m.
            radius_m: the arrival radius, m.
        """
        ring = [
            (radius_m * math.cos(a), radius_m * math.sin(a))
            for a in np.linspace(0.0, 2 * math.pi, DISK_CORNERS, endpoint=False)
        ]
        poly = api.polygon
        keep = set()
        for vid, (x, y) in zip(ids, dest_m, strict=True):
            vid, xy = str(vid), (float(x), float(y))
            keep.add(vid)
            if self.shown.get(vid) == xy:
                continue
            shape = [(xy[0] + dx, xy[1] + dy) for dx, dy in ring]
            if vid in self.shown:
                poly.setShape(DEST_SHAPE_PREFIX + vid, shape)
            else:
                poly.add(
                    DEST_SHAPE_PREFIX + vid,
                    shape,
                    self.colour.get(vid, UNCOLOURED),
                    fill=True,
                    polygonType=DEST_SHAPE_TYPE,
                    layer=DISK_LAYER,
                )
            self.shown[vid] = xy
        for vid in [v for v in self.shown if v not in keep]:
            poly.remove(DEST_SHAPE_PREFIX + vid)
            del self.shown[vid]
