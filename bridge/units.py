"""Every unit and frame conversion between the model and SUMO, as pure functions.

Model frame: centre of the car, heading as a unit vector, angles counter-clockwise from +x,
model units. SUMO frame: front-bumper centre, navigational degrees (0 = north = +y,
clockwise, in [0, 360)), metres and seconds.
"""

from __future__ import annotations

from dataclasses import dataclass
from decimal import Decimal

import numpy as np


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
    deg = np.asarray(np.degrees(np.arctan2(h[..., 0], h[..., 1])))
    return np.add(deg, 360.0, out=deg, where=deg < 0.0)  # in place: half np.where's cost


def angle_to_heading(angle: np.ndarray) -> np.ndarray:
    """Navigational degrees ``[...]`` -> unit heading ``[..., 2]``."""
    a = np.radians(np.asarray(angle, dtype=np.float64))
    out = np.empty(a.shape + (2,))  # filled by column: np.stack costs as much as sin and cos
    out[..., 0], out[..., 1] = np.sin(a), np.cos(a)  # (contiguous: the same SIMD loops)
    return out


def centre_to_front(centre: np.ndarray, heading: np.ndarray, length) -> np.ndarray:
    """Centre ``[..., 2]`` -> front-bumper centre, ``length`` along the heading."""
    return np.asarray(centre) + 0.5 * np.asarray(length)[..., None] * np.asarray(heading)


def front_to_centre(front: np.ndarray, heading: np.ndarray, length) -> np.ndarray:
    """Front-bumper centre ``[..., 2]`` -> centre."""
    return np.asarray(front) - 0.5 * np.asarray(length)[..., None] * np.asarray(heading)


def model_to_sumo(
    r: np.ndarray, v: np.ndarray, heading: np.ndarray, length_m, scale: Scale
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A learner's model state -> what ``moveToXY`` and ``setSpeed`` take.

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
    heading = np.asarray(heading, dtype=np.float64)
    front = centre_to_front(to_metres(r, scale), heading, np.asarray(length_m, np.float64))
    speed = to_mps(np.hypot(*np.asarray(v, dtype=np.float64).reshape(-1, 2).T), scale)
    return front, heading_to_angle(heading), speed


def sumo_to_model(
    front: np.ndarray, angle: np.ndarray, speed: np.ndarray, length_m, width_m, scale: Scale
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """What SUMO reports -> model state. Inverse of :func:`model_to_sumo`.

    The velocity is speed x heading: SUMO has no 2-D velocity, and for learners the
    heading follows the velocity (MODEL.md), so nothing is lost.

    Args:
        front: ``[n, 2]`` front-bumper centres (m); angle: ``[n]`` navigational degrees;
        speed: ``[n]`` m/s; length_m, width_m: ``[n]`` m.

    Returns:
        ``(r [n, 2], v [n, 2], heading [n, 2], length [n], width [n])`` in model units.
    """
    heading = angle_to_heading(angle).reshape(-1, 2)
    length_m = np.asarray(length_m, dtype=np.float64)
    centre = front_to_centre(np.asarray(front, np.float64).reshape(-1, 2), heading, length_m)
    v = from_mps(np.asarray(speed, dtype=np.float64), scale)[:, None] * heading
    return (
        from_metres(centre, scale),
        v,
        heading,
        from_metres(length_m, scale),
        from_metres(np.asarray(width_m, dtype=np.float64), scale),
    )


# -- lambda across worlds of other sizes ----------------------------------------------

#: the paper's car length (MODEL.md), in its own model units
PAPER_CAR_LENGTH = 260.0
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
