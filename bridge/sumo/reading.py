"""What SUMO reports, as arrays and then as :class:`~bridge.sim.backend.Bodies` in model
units: the reading half of the SUMO backend (:mod:`bridge.sumo.backend`), which hands in
its bound getters; nothing here imports libsumo.

SUMO's frame: front-bumper centre (m), navigational degrees, speed (m/s); the conversion
is :func:`bridge.core.units.sumo_to_model`.
"""

from __future__ import annotations

from itertools import chain

import numpy as np

from bridge.core.units import Scale, sumo_to_model
from bridge.sim.backend import Bodies

#: no bodies (0-length arrays: nothing in them to change)
EMPTY = Bodies.empty()
FIELDS = ("ids", "r", "v", "heading", "length", "width")


def getter_columns(ids: list[str], get_position, get_angle, get_speed) -> tuple:
    """``(ids, front [n, 2] m, angle [n] deg, speed [n] m/s)`` of vehicles, read by
    SUMO's getters.

    Placed learners, sensed vehicles and parked learners have no subscription: libsumo
    computes every subscription inside ``simulationStep`` and then converts the results
    to dicts, which costs more than the three getters. Each map runs in C; lists first,
    since ``fromiter`` over a list costs less than over the getters' map. A vehicle SUMO
    does not show gets ``INVALID_DOUBLE_VALUE``; one it does not know raises.

    Args:
        ids: the vehicles.
        get_position, get_angle, get_speed: libsumo's (or traci's) getters, ``id ->
            (x, y)``, ``id -> degrees``, ``id -> m/s``.
    """
    n = len(ids)
    pos = list(map(get_position, ids))
    front = np.fromiter(chain.from_iterable(pos), np.float64, 2 * n)
    angle = np.fromiter(list(map(get_angle, ids)), np.float64, n)
    speed = np.fromiter(list(map(get_speed, ids)), np.float64, n)
    return ids, front.reshape(n, 2), angle, speed


def to_bodies(
    ids: list[str], columns: tuple, size, scale: Scale, id_array: np.ndarray | None = None
) -> Bodies:
    """``ids`` (n >= 1) in model units.

    Args:
        ids: the bodies.
        columns: their front ``[n, 2]`` m, angle ``[n]`` deg, speed ``[n]`` m/s.
        size: ``[2, n]`` lengths, widths (m) of ``ids``, or a dict id -> (length, width).
        scale: model units in SI.
        id_array: ``ids`` as an array, if at hand.
    """
    front, angle, speed = columns
    if isinstance(size, dict):
        size = np.array([size[i] for i in ids], dtype=np.float64).T
    r, v, heading, length_u, width_u = sumo_to_model(front, angle, speed, size[0], size[1], scale)
    if id_array is None:
        id_array = np.array(ids, dtype=object)
    return Bodies(id_array, r, v, heading, length_u, width_u)


def concat(a: Bodies, b: Bodies) -> Bodies:
    """The bodies of ``a``, then those of ``b``."""
    if not len(a):
        return b
    return Bodies(*(np.concatenate((getattr(a, f), getattr(b, f))) for f in FIELDS))
