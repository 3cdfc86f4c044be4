"""Galilean and permutation invariants of MODEL.md.

The pair kernel is written once (:func:`pair_kernel`); :func:`all_pairs` maps it over every
(particle, body) pair. A neighbour-list mapper is the other mapper over the same kernel.
Both the activation invariants (inputs, at time t) and the interaction terms of the loss
(at the estimated next state) are pair sums of the same kernel.

Shapes: ``n`` learning particles, ``m`` bodies they sense (the learning particles
themselves first, then any other sensed bodies). Model units throughout. Kinds of bodies
and walls (MODEL.md section 15): :class:`BodyKinds`, :func:`kind_terms`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from bridge.core.config import KINDS

if TYPE_CHECKING:  # torch is imported inside the functions: the compiled path never loads it
    from torch import Tensor


def safe_norm(vec: Tensor, floor: float) -> Tensor:
    """``max(|vec|, floor)`` along the last axis, with zero gradient below the floor.

    Clamping the squared norm (not the norm) keeps the gradient finite at ``vec = 0``.

    Args:
        vec: ``[..., 2]``.
        floor: smallest returned value (> 0).

    Returns:
        ``[...]``.
    """
    import torch

    return torch.sqrt(torch.clamp((vec * vec).sum(-1), min=floor * floor))


def pair_kernel(dr: Tensor, dv: Tensor, floor: float, extent: float = 0.0) -> tuple[Tensor, Tensor]:
    """The two pair terms psi1, psi2 (before the lambda weights).

    psi1 = 1/|dr|^3 and psi2 = -(dv . dr)/|dr|^4, with ``|dr|`` clamped to ``floor``. With
    a size-aware ``extent`` c > 0 (an option; the paper has none) the gap
    d = max(|dr| - c, floor) replaces the distance: psi1 = 1/d^3 and
    psi2 = -(dv . dr)/(|dr| d^3), so the terms diverge where the gap closes.

    Args:
        dr: ``[..., 2]`` r_alpha - r_beta.
        dv: ``[..., 2]`` v_alpha - v_beta.
        floor: distance floor (model length units).
        extent: subtracted from the centre distance (model length units).

    Returns:
        ``(psi1, psi2)``, each ``[...]``.
    """
    import torch

    d = safe_norm(dr, floor)
    if extent == 0.0:
        d2 = d * d
        return 1.0 / (d2 * d), -(dv * dr).sum(-1) / (d2 * d2)
    gap = torch.clamp(d - extent, min=floor)
    gap3 = gap * gap * gap
    return 1.0 / gap3, -(dv * dr).sum(-1) / (d * gap3)


CHUNK_PAIRS = 1 << 22  # pairs per block: exact mode never builds an n x m array at large n


def all_pairs(
    pos: Tensor,
    vel: Tensor,
    body_pos: Tensor,
    body_vel: Tensor,
    floor: float,
    cutoff: float | None = None,
    extent: float = 0.0,
    columns: Tensor | None = None,
) -> tuple[Tensor, Tensor]:
    """Sum the pair kernel over all bodies except each particle itself.

    Particle ``i`` is body ``i`` (the learning particles come first among the bodies), so
    the self pair is the diagonal ``j == i`` for ``i < n``. Rows are processed in blocks
    of at most ``CHUNK_PAIRS`` pairs.

    Args:
        pos: ``[n, 2]`` positions of the particles being updated.
        vel: ``[n, 2]`` their velocities.
        body_pos: ``[m, 2]`` positions of every sensed body, m >= n.
        body_vel: ``[m, 2]`` their velocities.
        floor: distance floor.
        cutoff: pairs at distance >= cutoff are left out (None: none are).
        extent: the pair kernel's size-aware extent.
        columns: ``[m]`` bool, the bodies to sum over (None: all).

    Returns:
        ``(S1, S2)``, each ``[n]``: sums of psi1 and psi2 over beta != alpha.
    """
    import torch

    n, m = pos.shape[0], body_pos.shape[0]
    rows = max(1, CHUNK_PAIRS // max(m, 1))
    zero = torch.zeros((), dtype=pos.dtype, device=pos.device)
    cols = torch.arange(m, device=pos.device)
    s1, s2 = [], []
    for lo in range(0, n, rows):
        hi = min(n, lo + rows)
        dr = pos[lo:hi, None, :] - body_pos[None, :, :]
        dv = vel[lo:hi, None, :] - body_vel[None, :, :]
        psi1, psi2 = pair_kernel(dr, dv, floor, extent)
        keep = cols[None, :] != torch.arange(lo, hi, device=pos.device)[:, None]
        if cutoff is not None:
            keep = keep & ((dr * dr).sum(-1) < cutoff * cutoff)
        if columns is not None:
            keep = keep & columns[None, :]
        s1.append(torch.where(keep, psi1, zero).sum(1))
        s2.append(torch.where(keep, psi2, zero).sum(1))
    if not s1:
        return pos.new_zeros(0), pos.new_zeros(0)
    return torch.cat(s1), torch.cat(s2)


def interaction_terms(
    pos: Tensor,
    vel: Tensor,
    body_pos: Tensor,
    body_vel: Tensor,
    lambda1: float,
    lambda2: float,
    floor: float,
    cutoff: float | None = None,
    extent: float = 0.0,
    kinds: BodyKinds | None = None,
) -> tuple[Tensor, Tensor]:
    """phi1 = lambda1 sum 1/d^3 and phi2 = -lambda2 sum dv.dr/d^4 (MODEL.md).

    Used with the state at t for the inputs, and with the estimates (rho, u) for the loss.
    With ``kinds`` the sums of :func:`kind_terms` instead (each kind its own lambdas and
    extent, and the walls; ``lambda1``, ``lambda2`` and ``extent`` unused).

    Returns:
        ``(phi1, phi2)``, each ``[n]``.
    """
    if kinds is not None:
        return kind_terms(pos, vel, body_pos, body_vel, kinds, floor, cutoff)
    s1, s2 = all_pairs(pos, vel, body_pos, body_vel, floor, cutoff, extent)
    return lambda1 * s1, lambda2 * s2


def destination_terms(r: Tensor, v: Tensor, dest: Tensor, floor: float) -> tuple[Tensor, Tensor]:
    """phi3 = v . (r - R)/|r - R| and phi4 = |v| (MODEL.md).

    On the destination itself (r = R) phi3 is 0.

    Args:
        r, v, dest: ``[n, 2]``.

    Returns:
        ``(phi3, phi4)``, each ``[n]``.
    """
    import torch

    to = r - dest
    phi3 = (v * to).sum(-1) / safe_norm(to, floor)
    phi4 = torch.sqrt((v * v).sum(-1))
    return phi3, phi4


def activation_invariants(
    r: Tensor,
    v: Tensor,
    dest: Tensor,
    body_pos: Tensor,
    body_vel: Tensor,
    lambda1: float,
    lambda2: float,
    floor: float,
    cutoff: float | None = None,
    extent: float = 0.0,
    kinds: BodyKinds | None = None,
) -> Tensor:
    """The input vector x(t) = (phi1, phi2, phi3, phi4) of every learning particle.

    Args:
        r, v, dest: ``[n, 2]`` state of the learning particles at t and their destinations.
        body_pos, body_vel: ``[m, 2]`` every sensed body at t, learning particles first.
        kinds: kinds of bodies and walls (:func:`interaction_terms`); None: one kind.

    Returns:
        ``[n, 4]``.
    """
    import torch

    phi1, phi2 = interaction_terms(
        r, v, body_pos, body_vel, lambda1, lambda2, floor, cutoff, extent, kinds
    )
    phi3, phi4 = destination_terms(r, v, dest, floor)
    return torch.stack((phi1, phi2, phi3, phi4), dim=-1)


# -- kinds of bodies and walls (MODEL.md section 15) -------------------------------------

#: the kind code of a wall segment
WALL = KINDS.index("wall")


@dataclass(frozen=True)
class BodyKinds:
    """What the kinds path adds to a snapshot.

    Attributes:
        code: ``[m]`` int, each body's code of :data:`bridge.core.config.KINDS` (the
            learning particles, first, are cars: 0).
        table: ``(lambda1, lambda2, extent)`` of each kind, in the codes' order
            (:attr:`bridge.core.config.ModelConfig.kind_table`).
        walls: ``[w, 4]`` segments (x0, y0, x1, y1), or None.
    """

    code: Tensor
    table: tuple[tuple[float, float, float], ...]
    walls: Tensor | None = None


def closest_points(pos: Tensor, walls: Tensor) -> Tensor:
    """The point of each segment closest to each position (a segment of no length: its
    start).

    Args:
        pos: ``[n, 2]``; walls: ``[w, 4]`` rows (x0, y0, x1, y1).

    Returns:
        ``[n, w, 2]``.
    """
    import torch

    a, ab = walls[:, :2], walls[:, 2:] - walls[:, :2]
    len2 = (ab * ab).sum(-1)
    t = ((pos[:, None, :] - a[None]) * ab[None]).sum(-1) / torch.where(len2 > 0, len2, 1.0)
    return a[None] + torch.clamp(t, 0.0, 1.0)[..., None] * ab[None]


def kind_terms(
    pos: Tensor,
    vel: Tensor,
    body_pos: Tensor,
    body_vel: Tensor,
    kinds: BodyKinds,
    floor: float,
    cutoff: float | None = None,
) -> tuple[Tensor, Tensor]:
    """phi1 = sum_k lambda1_k sum_{beta of kind k} psi1(.; c_k), phi2 likewise with
    lambda2_k, then each wall segment as one body of kind wall at its closest point q_s(pos),
    at rest (MODEL.md section 15). q_s is a constant in the gradient, as every other body's
    estimate is. With ``cutoff`` the walls at distance >= it are left out too.

    Args:
        pos, vel: ``[n, 2]`` the particles (r, v at t; rho, u for the loss).
        body_pos, body_vel: ``[m, 2]`` every body, learning particles first.
        kinds: the bodies' codes, the kind table and the walls.

    Returns:
        ``(phi1, phi2)``, each ``[n]``.
    """
    import torch

    phi1, phi2 = pos.new_zeros(pos.shape[0]), pos.new_zeros(pos.shape[0])
    for k, (l1, l2, extent) in enumerate(kinds.table):
        of_k = kinds.code == k
        if bool(of_k.any()):
            s1, s2 = all_pairs(pos, vel, body_pos, body_vel, floor, cutoff, extent, of_k)
            phi1, phi2 = phi1 + l1 * s1, phi2 + l2 * s2
    if kinds.walls is None or len(kinds.walls) == 0:
        return phi1, phi2
    l1, l2, extent = kinds.table[WALL]
    dr = pos[:, None, :] - closest_points(pos, kinds.walls).detach()
    psi1, psi2 = pair_kernel(dr, vel[:, None, :].expand_as(dr), floor, extent)
    if cutoff is not None:
        keep = (dr * dr).sum(-1) < cutoff * cutoff
        zero = torch.zeros((), dtype=pos.dtype, device=pos.device)
        psi1, psi2 = torch.where(keep, psi1, zero), torch.where(keep, psi2, zero)
    return phi1 + l1 * psi1.sum(1), phi2 + l2 * psi2.sum(1)
