"""What every policy speaks: its input and output, the protocol, and the baselines' kinematics.

The coupling loop groups the bodies it drives by policy and asks each policy for its
bodies' motion over one step from the same snapshot at t. Every policy senses every other
body (other policies' bodies, SUMO-driven vehicles, persons) as ``others``. The baselines
(``straight``, ``orca``, the JuPedSim models) give only a new velocity v(t + eps); one
integration rule serves them all, explicit Euler on the new velocity r(t + eps) = r(t) +
eps v(t + eps) (:func:`bridge.model.kinematics.euler_np`), the rule RVO2 and JuPedSim apply
themselves, under which ORCA's collision-free guarantee holds. Their heading is the
direction of their velocity (the last one while at rest), so the collision test orients
their rectangles along the velocity.

A baseline drives at the learned car's free cruising speed :data:`CRUISE` towards its
destination when nothing is in the way: the speed that minimises the paper's own phi0
alone, s = (1 - s^2)^(3/2), s = 0.5636 v_max (measured on the ``alone`` preset: median
speed 0.56362 over steps 200-3000, seeds 0-2, both the faithful and the stabilised model).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from bridge.model.kinematics import euler_np, heading_np

#: the learned car's free cruising speed in units of v_max: s = (1 - s^2)^(3/2)
CRUISE = 0.5636241621613103
#: the learned car's top speed in units of v_max: sigmoid(sqrt 2) (MODEL.md)
TOP_SPEED = 1.0 / (1.0 + math.exp(-math.sqrt(2.0)))


@dataclass(frozen=True)
class PolicyInput:
    """One policy's bodies at the start of a step, and everything else it senses.

    Attributes:
        step: index of the step.
        ids: ``[n]`` the policy's bodies.
        r, v, heading, dest: ``[n, 2]`` model units (dest: the destination R in use).
        W, b, h: the bodies' network parameters ``[n, 26, 28]``, ``[n, 26]``, hidden
            state ``[n, 24]`` (used by the learned model only).
        others_ids: ``[m]`` every other body; others_r, others_v, others_heading: ``[m, 2]``.
        others_length, others_width: ``[m]``.
        buffers: optional ``(W, b, h)`` arrays shaped like W, b, h that the policy may
            write its new parameters into and return as its output's W, b, h, instead of
            allocating (the learned model does). The coupling lends them for this call only:
            nobody else holds them (see ``Coupling._buffers``).
        others_kind: ``[m]`` int8, each other body's kind, a code of
            :data:`bridge.core.config.KINDS` (0 car, 1 vehicle, 2 person); None: all cars.
        length, width: ``[n]`` the policy's bodies' own sizes (a scenario's learning
            vTypes may differ); None: every one the run's car.

    A policy keeps no reference to the input's arrays after :meth:`Policy.step` returns.
    """

    step: int
    ids: np.ndarray
    r: np.ndarray
    v: np.ndarray
    heading: np.ndarray
    dest: np.ndarray
    W: np.ndarray
    b: np.ndarray
    h: np.ndarray
    others_ids: np.ndarray
    others_r: np.ndarray
    others_v: np.ndarray
    others_heading: np.ndarray
    others_length: np.ndarray
    others_width: np.ndarray
    buffers: tuple | None = None
    others_kind: np.ndarray | None = None
    length: np.ndarray | None = None
    width: np.ndarray | None = None


@dataclass(frozen=True)
class PolicyOutput:
    """What a policy decided for its bodies (numpy, model units).

    Attributes:
        r_next, v_next, heading_next: ``[n, 2]`` at t + eps.
        inputs: ``[n, 4]`` phi1..phi4 (NaN where the policy has none).
        loss: ``[n, 4]`` H, phi0, phi1, phi2 (NaN where the policy has none).
        W, b, h: the parameters to carry (the input's where the policy does not learn,
            or the input's ``buffers`` written in place). They pass to the coupling: the
            policy keeps no reference to them.
        grad_norm: ``[n]`` the learned model's gradient norms, NaN where the new W or b
            is not finite (the compiled kernel's certificate), or None.
    """

    r_next: np.ndarray
    v_next: np.ndarray
    heading_next: np.ndarray
    inputs: np.ndarray
    loss: np.ndarray
    W: np.ndarray
    b: np.ndarray
    h: np.ndarray
    grad_norm: np.ndarray | None = None


class Policy(Protocol):
    """Decides the next velocity (and with it the motion) of a group of bodies.

    Attributes:
        name: the registry name.
        checked: the output fields that must stay finite (the loop stops with
            :class:`~bridge.core.errors.ModelDiverged` otherwise).
        quick_checked: optional, six output fields whose finiteness implies checked's
            (read in one compiled pass; see :class:`LearnedPolicy`).
    """

    name: str
    checked: tuple[str, ...]

    def step(self, inp: PolicyInput) -> PolicyOutput:
        """The motion of ``inp``'s bodies over one step, from the snapshot at t."""


def per_body(value: float, own: np.ndarray | None, reference: float, n: int) -> np.ndarray:
    """A length given for the run's car, for each of a policy's ``n`` bodies ``[n]``:
    ``value`` where a body's own size (``own [n]``: its length or diagonal, None: the
    car's) is the car's ``reference`` (to 1e-9, so those keep their bits), elsewhere
    ``value`` scaled by ``own / reference``."""
    out = np.full(n, float(value))
    if own is not None and len(own):
        other = ~np.isclose(own, reference, rtol=1e-9, atol=0.0)
        out[other] = value * own[other] / reference
    return out


def nan_rows(n: int) -> np.ndarray:
    return np.full((n, 4), np.nan)


def towards(r: np.ndarray, dest: np.ndarray, speed: float, eps: float) -> np.ndarray:
    """``[n, 2]`` velocity of magnitude ``speed`` from r to dest, slower where a step of
    ``eps`` would overshoot it (zero on the destination)."""
    d = dest - r
    dist = np.hypot(d[:, 0], d[:, 1])
    scale = np.minimum(speed, dist / eps) / np.where(dist > 0, dist, 1.0)
    return d * scale[:, None]


def baseline_output(inp: PolicyInput, v_next: np.ndarray, eps: float) -> PolicyOutput:
    """The baselines' one integration rule (explicit Euler on the new velocity) and
    heading along the velocity."""
    v_next = np.asarray(v_next, dtype=np.float64)
    n = len(inp.ids)
    return PolicyOutput(
        euler_np(inp.r, v_next, eps),
        v_next,
        heading_np(v_next, inp.heading),
        nan_rows(n),
        nan_rows(n),
        inp.W,
        inp.b,
        inp.h,
    )
