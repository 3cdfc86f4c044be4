"""What SUMO reports, as arrays and then as :class:`~bridge.sim.backend.Bodies` in model
units: the reading half of the SUMO backend (:mod:`bridge.sumo.backend`), which hands in
its bound getters; nothing here imports libsumo.

SUMO's frame: front-bumper centre (m), navigational degrees, speed (m/s); the conversion
is :func:`bridge.core.units.sumo_to_model`.
"""

from __future__ import annotations

from itertools import chain
from operator import itemgetter
from typing import NamedTuple

import numpy as np

from bridge.core.units import Scale, sumo_to_model
from bridge.sim.backend import Bodies

#: no bodies (0-length arrays: nothing in them to change)
EMPTY = Bodies.empty()


class Rows(NamedTuple):
    """Bodies as SUMO gave them (n >= 1): ``ids`` SUMO's, ``named`` the model's (a person's
    prefixed: :data:`bridge.model.contacts.PERSON_PREFIX`), ``front [n, 2]`` m, ``angle
    [n]`` deg, ``speed [n]`` m/s, ``size`` ``[2, n]`` lengths, widths (m) or a list of
    (length, width), ``types`` the vType ids."""

    ids: list
    named: list
    front: np.ndarray
    angle: np.ndarray
    speed: np.ndarray
    size: object
    types: list


#: no rows read (a step's read that found no one)
EMPTY_ROWS = Rows([], [], np.empty((0, 2)), np.empty(0), np.empty(0), np.empty((2, 0)), [])
#: what SUMO answers for the position of a body it hides (libsumo.INVALID_DOUBLE_VALUE)
INVALID_DOUBLE = -1073741824.0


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


def shown(ids: list[str], front, angle, speed) -> tuple:
    """The bodies of ``(ids, front, angle, speed)`` SUMO shows now.

    SUMO answers :data:`INVALID_DOUBLE` for a body it hides (one neither on the road, nor
    parked, nor moved through TraCI this step: a car while it teleports, an off-road car
    left alone), in its getters and subscriptions alike: such a body is left out, never
    read at -2^30 m. The same list comes back when nobody is left out.
    """
    keep = front[:, 0] != INVALID_DOUBLE
    if keep.all():
        return ids, front, angle, speed
    return (
        [i for i, k in zip(ids, keep.tolist(), strict=True) if k],
        front[keep],
        angle[keep],
        speed[keep],
    )


def subscription_columns(res: dict, ids: list[str], pos, angle_key, speed_key) -> tuple:
    """``(ids, front [n, 2], angle [n], speed [n])`` of ``ids`` (n >= 1) from subscription
    results (the persons'), keyed by the variables ``pos``, ``angle_key``, ``speed_key``.

    Every per-body step runs in C (itemgetter, map, fromiter): no Python frame per body.
    itemgetter of one key returns the row itself, not a tuple.
    """
    n = len(ids)
    rows = (res[ids[0]],) if n == 1 else itemgetter(*ids)(res)
    front = np.fromiter(chain.from_iterable(map(itemgetter(pos), rows)), np.float64, 2 * n)
    angle = np.fromiter(map(itemgetter(angle_key), rows), np.float64, n)
    speed = np.fromiter(map(itemgetter(speed_key), rows), np.float64, n)
    return ids, front.reshape(n, 2), angle, speed


def with_held(ids: list[str], live: tuple, held: dict) -> tuple:
    """``(ids, front, angle, speed)`` of ``ids`` in their order: the rows of ``live`` (the
    columns of those not held, read from SUMO), and each held one's ``held[id]`` = (front
    x, y m, angle deg, speed m/s), the state the model last gave it
    (:mod:`bridge.sumo.losses`)."""
    n = len(ids)
    front, angle, speed = np.empty((n, 2)), np.empty(n), np.empty(n)
    row = {vid: k for k, vid in enumerate(live[0])}
    for k, vid in enumerate(ids):
        j = row.get(vid)
        if j is None:
            x, y, a, v = held[vid]
            front[k, 0], front[k, 1], angle[k], speed[k] = x, y, a, v
        else:
            front[k], angle[k], speed[k] = live[1][j], live[2][j], live[3][j]
    return ids, front, angle, speed
