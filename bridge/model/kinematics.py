"""Non-trainable kinematics of MODEL.md: trapezoid position update and heading."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # torch is imported inside the functions: the compiled path never loads it
    from torch import Tensor


def integrate(r: Tensor, v: Tensor, v_next: Tensor, eps: float) -> Tensor:
    """r(t + eps) = r(t) + eps/2 (v(t) + v(t + eps)).

    Also the own estimate rho_alpha of the loss, with v(t + eps) = u_alpha.

    Args:
        r, v, v_next: ``[n, 2]``.

    Returns:
        ``[n, 2]``.
    """
    return r + 0.5 * eps * (v + v_next)


def heading_of(v: Tensor, previous: Tensor) -> Tensor:
    """o = v/|v| where |v| > 0, else the previous heading.

    Args:
        v: ``[n, 2]`` velocities.
        previous: ``[n, 2]`` headings to keep where v = 0.

    Returns:
        ``[n, 2]`` unit vectors.
    """
    import torch

    speed = torch.sqrt((v * v).sum(-1, keepdim=True))
    moving = speed > 0
    return torch.where(moving, v / torch.where(moving, speed, torch.ones_like(speed)), previous)


def estimate_others(r: Tensor, v: Tensor, eps: float, order: int) -> tuple[Tensor, Tensor]:
    """Estimates (rho_beta, u_beta) of bodies the particle does not control.

    First order: rho = r + eps v, u = v. Zeroth order: rho = r, u = v.

    Args:
        r, v: ``[m, 2]`` bodies at t.

    Returns:
        ``(rho [m, 2], u [m, 2])``.
    """
    if order == 1:
        return r + eps * v, v
    return r, v


def euler_np(r: np.ndarray, v_next: np.ndarray, eps: float) -> np.ndarray:
    """The baselines' integration rule: r(t + eps) = r(t) + eps v(t + eps) (explicit
    Euler on the new velocity, as RVO2 and JuPedSim move their agents).

    Args:
        r, v_next: ``[n, 2]`` numpy.

    Returns:
        ``[n, 2]``.
    """
    return r + eps * v_next


def heading_np(v: np.ndarray, previous: np.ndarray) -> np.ndarray:
    """:func:`heading_of` on numpy ``[n, 2]`` arrays: v/|v| where |v| > 0, else previous."""
    speed = np.hypot(v[:, 0], v[:, 1])[:, None]
    moving = speed > 0
    return np.where(moving, v / np.where(moving, speed, 1.0), previous)
