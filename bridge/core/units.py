"""Every unit and frame conversion between the model and SUMO, as pure functions.

Model frame: centre of the car, heading as a unit vector, angles counter-clockwise from +x,
model units. SUMO frame: front-bumper centre, navigational degrees (0 = north = +y,
clockwise, in [0, 360)), metres and seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from decimal import Decimal

import numpy as np

from bridge.core import jit as aot
from bridge.core import libm
from bridge.core.jit import njit


@dataclass(frozen=True)
class Scale:
    """Model units in SI.

    Attributes:
        metres: metres per model length unit.
        seconds: seconds per model time unit.
    """

    metres: float = 1.0
    seconds: float = 1.0

    @staticmethod
    def sumo(max_speed: float, step_length: float, eps: float = 1.0) -> Scale:
        """The bridge's convention: the model's v_max = 1 is the vType's ``maxSpeed``
        and one model step ``eps`` is SUMO's step length.

        The products are rounded once, in decimal: ``0.2 m/s x 0.1 s`` is
        0.020000000000000004 in binary floating point, while the double nearest 0.02 makes
        scenario lengths written in metres (5.2 m, 100 m) map onto the model's round
        numbers (260, 5000) exactly.

        Args:
            max_speed: m/s (the learning vType's maxSpeed).
            step_length: s (SUMO's step length).
            eps: model time per step.
        """
        d = [Decimal(repr(float(a))) for a in (max_speed, step_length, eps)]
        seconds = d[1] / d[2]
        return Scale(metres=float(d[0] * seconds), seconds=float(seconds))

    @property
    def speed(self) -> float:
        """(m/s) per (model length / model time)."""
        return self.metres / self.seconds


def to_metres(x: np.ndarray, scale: Scale) -> np.ndarray:
    return np.asarray(x) * scale.metres


def from_metres(x: np.ndarray, scale: Scale) -> np.ndarray:
    return np.asarray(x) / scale.metres


def to_mps(v: np.ndarray, scale: Scale) -> np.ndarray:
    return np.asarray(v) * scale.speed


def from_mps(v: np.ndarray, scale: Scale) -> np.ndarray:
    return np.asarray(v) / scale.speed


def heading_to_angle(heading: np.ndarray) -> np.ndarray:
    """Unit heading ``[..., 2]`` -> navigational degrees ``[...]`` in [0, 360)."""
    h = np.asarray(heading, dtype=np.float64)
    deg = np.asarray(np.degrees(libm.atan2(h[..., 0], h[..., 1])))
    return np.add(deg, 360.0, out=deg, where=deg < 0.0)  # in place: half np.where's cost


def angle_to_heading(angle: np.ndarray) -> np.ndarray:
    """Navigational degrees ``[...]`` -> unit heading ``[..., 2]``."""
    a = np.radians(np.asarray(angle, dtype=np.float64))
    out = np.empty(a.shape + (2,))  # filled by column: np.stack costs as much as sin and cos
    out[..., 0], out[..., 1] = libm.sin_cos(a)
    return out


def centre_to_front(centre: np.ndarray, heading: np.ndarray, length) -> np.ndarray:
    """Centre ``[..., 2]`` -> front-bumper centre, ``length`` along the heading."""
    return np.asarray(centre) + 0.5 * np.asarray(length)[..., None] * np.asarray(heading)


def front_to_centre(front: np.ndarray, heading: np.ndarray, length) -> np.ndarray:
    """Front-bumper centre ``[..., 2]`` -> centre."""
    return np.asarray(front) - 0.5 * np.asarray(length)[..., None] * np.asarray(heading)


# The two compound conversions run every SUMO step, where numpy's dozen small calls on a
# few cars cost more than the arithmetic; compiled, they are one pass. They are the
# elementary functions above composed, operation for operation (the same products, sums
# and libm calls in the same order: :mod:`bridge.core.libm`), and tests/test_units.py
# holds them to those functions' bits.
_DEGREES, _RADIANS = 180.0 / math.pi, math.pi / 180.0  # as np.degrees, np.radians
_F8 = np.dtype(np.float64)


@njit(cache=True)
def _model_to_sumo(r, v, heading, length_m, metres, mps, front, angle, speed):
    for i in range(r.shape[0]):
        hx, hy = heading[i, 0], heading[i, 1]
        half = 0.5 * length_m[i]
        front[i, 0] = r[i, 0] * metres + half * hx  # centre_to_front(to_metres(r))
        front[i, 1] = r[i, 1] * metres + half * hy
        d = math.atan2(hx, hy) * _DEGREES  # heading_to_angle
        angle[i] = d + 360.0 if d < 0.0 else d
        speed[i] = math.hypot(v[i, 0], v[i, 1]) * mps  # to_mps(|v|)


@njit(cache=True)
def _sumo_to_model(
    front, angle, speed, length_m, width_m, metres, mps, r, v, heading, length, width
):
    for i in range(front.shape[0]):
        a = angle[i] * _RADIANS  # angle_to_heading
        hx, hy = math.sin(a), math.cos(a)
        heading[i, 0], heading[i, 1] = hx, hy
        half = 0.5 * length_m[i]
        r[i, 0] = (front[i, 0] - half * hx) / metres  # from_metres(front_to_centre(front))
        r[i, 1] = (front[i, 1] - half * hy) / metres
        s = speed[i] / mps  # from_mps(speed) x heading
        v[i, 0], v[i, 1] = s * hx, s * hy
        length[i], width[i] = length_m[i] / metres, width_m[i] / metres


def _rows(x, shape: tuple) -> np.ndarray:
    """``x`` as a C-contiguous float64 array of ``shape`` (reshaped, or broadcast when it
    is one value): the compiled conversions' (and the build's) argument types."""
    if type(x) is np.ndarray and x.shape == shape and x.dtype == _F8 and x.flags.c_contiguous:
        return x  # the SUMO adapter's every call: the check inline, not through jit.fits
    a = np.asarray(x, dtype=np.float64)
    return np.ascontiguousarray(
        a.reshape(shape) if a.size == math.prod(shape) else np.broadcast_to(a, shape)
    )


def model_to_sumo(
    r: np.ndarray, v: np.ndarray, heading: np.ndarray, length_m, scale: Scale
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A learner's model state -> what ``moveToXY`` and ``setSpeed`` take:
    :func:`centre_to_front` of :func:`to_metres`, :func:`heading_to_angle` and
    :func:`to_mps` of the speed, in one compiled pass.

    Args:
        r: ``[n, 2]`` centres (model units).
        v: ``[n, 2]`` velocities (model units); only the magnitude goes to SUMO, since
            the heading carries the direction.
        heading: ``[n, 2]`` unit headings.
        length_m: ``[n]`` car lengths in metres (as SUMO reports them).
        scale: the run's :class:`Scale`.

    Returns:
        ``(front [n, 2] m, angle [n] navigational degrees, speed [n] m/s)``.
    """
    n = np.size(r) // 2
    args = (_rows(r, (n, 2)), _rows(v, (n, 2)), _rows(heading, (n, 2)), _rows(length_m, (n,)))
    front, angle, speed = np.empty((n, 2)), np.empty(n), np.empty(n)
    aot.pick("model_to_sumo", _model_to_sumo)(
        *args, float(scale.metres), float(scale.speed), front, angle, speed
    )
    return front, angle, speed


def sumo_to_model(
    front: np.ndarray, angle: np.ndarray, speed: np.ndarray, length_m, width_m, scale: Scale
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """What SUMO reports -> model state. Inverse of :func:`model_to_sumo`:
    :func:`angle_to_heading`, :func:`from_metres` of :func:`front_to_centre`, and the
    velocity :func:`from_mps` (speed) x heading, in one compiled pass.

    The velocity is speed x heading: SUMO has no 2-D velocity, and for learners the
    heading follows the velocity (MODEL.md), so nothing is lost.

    Args:
        front: ``[n, 2]`` front-bumper centres (m); angle: ``[n]`` navigational degrees;
        speed: ``[n]`` m/s; length_m, width_m: ``[n]`` m.

    Returns:
        ``(r [n, 2], v [n, 2], heading [n, 2], length [n], width [n])`` in model units.
    """
    n = np.size(front) // 2
    args = (
        _rows(front, (n, 2)),
        _rows(angle, (n,)),
        _rows(speed, (n,)),
        _rows(length_m, (n,)),
        _rows(width_m, (n,)),
    )
    r, v, heading, length, width = (
        np.empty((n, 2)),
        np.empty((n, 2)),
        np.empty((n, 2)),
        np.empty(n),
        np.empty(n),
    )
    aot.pick("sumo_to_model", _sumo_to_model)(
        *args, float(scale.metres), float(scale.speed), r, v, heading, length, width
    )
    return r, v, heading, length, width


# -- lambda across worlds of other sizes ----------------------------------------------

#: the paper's car (bridge/model/MODEL.md), length x width in its own model units: the
#: standalone world's car, and the size lambda is given for (``lambda_units=paper``)
PAPER_CAR_LENGTH, PAPER_CAR_WIDTH = 260.0, 140.0
#: lambda^(1/3) (the distance where phi1 = 1) more than this factor off the car's length
#: draws a warning: cars then pass far apart or overlap before they feel each other
PASSING_DISTANCE_FACTOR = 4.0


def lambda_from_paper(lam: float, car_length: float) -> float:
    """A lambda of the paper's world (a car 260 units long) in a world whose car is
    ``car_length`` units long: phi1 = lambda1/d^3 and phi2 ~ lambda2 dv.dr/d^4 are unchanged
    when every length grows by k and lambda by k^3, so lambda x (car_length / 260)^3."""
    return float(lam) * (float(car_length) / PAPER_CAR_LENGTH) ** 3


def passing_distance(lam: float) -> float:
    """The distance (model units) where phi1 = lambda/d^3 reaches 1: roughly where two
    head-on cars pass (README: 100 at lambda = 1e6, 310 at 3e7)."""
    return float(lam) ** (1.0 / 3.0) if lam > 0 else 0.0
