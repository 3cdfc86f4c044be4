"""The model's equations compiled (numba): per particle on scalars, and the pair sums over
a block of particles. Each mirrors one reference function of the torch modules, which it
names; ``tests/test_kernels.py`` compares each with it (``test_equation_*``). The step
that composes them, and the derivation of its backward pass: :mod:`bridge.model.kernels`.
"""

from __future__ import annotations

import math

from bridge.core.jit import njit
from bridge.model.network import Z_TINY

# -- the equations, per particle (scalars) ----------------------------------------------


@njit(cache=True, inline="always", error_model="numpy")
def pair(dx, dy, dvx, dvy, floor2, extent, floor):
    """The pair kernel with its gradient; mirrors :func:`bridge.model.invariants.pair_kernel`.

    psi1 = 1/d^3, psi2 = -(dv.dr)/d^4 with d = max(|dr|, floor). Below the floor d is a
    constant, so only psi2's numerator varies. Branch-free, so pair loops vectorise (the
    one branch, on the run's constant ``extent``, is the same for every pair; > 0 gives
    :func:`pair_gap`).

    Returns:
        (psi1, psi2, dpsi1/ddr x, y, dpsi2/ddr x, y, dpsi2/ddv x, y).
    """
    if extent > 0.0:
        return pair_gap(dx, dy, dvx, dvy, floor2, extent, floor)
    d2 = dx * dx + dy * dy
    free = 1.0 if d2 >= floor2 else 0.0
    inv2 = 1.0 / max(d2, floor2)
    inv4 = inv2 * inv2
    psi1 = inv2 * math.sqrt(inv2)
    dot = dvx * dx + dvy * dy
    g1 = -3.0 * psi1 * inv2 * free
    g2 = 4.0 * dot * inv4 * inv2 * free
    # fmt: off
    return (psi1, -dot * inv4,                              # psi1, psi2
            g1 * dx, g1 * dy,                               # d psi1 / d dr
            -dvx * inv4 + g2 * dx, -dvy * inv4 + g2 * dy,   # d psi2 / d dr
            -dx * inv4, -dy * inv4)                         # d psi2 / d dv
    # fmt: on


@njit(cache=True, inline="always", error_model="numpy")
def pair_gap(dx, dy, dvx, dvy, floor2, extent, floor):
    """The size-aware pair kernel with its gradient; mirrors
    :func:`bridge.model.invariants.pair_kernel` with ``extent`` > 0.

    n = max(|dr|, floor), g = max(n - extent, floor): psi1 = 1/g^3, psi2 = -(dv.dr)/(n g^3).
    Where a clamp binds, its variable is a constant (zero gradient), as in the reference.
    """
    d2 = dx * dx + dy * dy
    free = 1.0 if d2 >= floor2 else 0.0
    nrm = math.sqrt(max(d2, floor2))
    gap = nrm - extent
    open_ = free if gap >= floor else 0.0
    ig = 1.0 / max(gap, floor)
    ig3 = ig * ig * ig
    inrm = 1.0 / nrm
    dot = dvx * dx + dvy * dy
    g1 = -3.0 * ig3 * ig * open_ * inrm
    g2 = dot * inrm * inrm * ig3 * (free * inrm + 3.0 * ig * open_)
    c = inrm * ig3
    # fmt: off
    return (ig3, -dot * c,                          # psi1, psi2
            g1 * dx, g1 * dy,                       # d psi1 / d dr
            -dvx * c + g2 * dx, -dvy * c + g2 * dy, # d psi2 / d dr
            -dx * c, -dy * c)                       # d psi2 / d dv
    # fmt: on


@njit(cache=True, inline="always", error_model="numpy")
def destination_inputs(tx, ty, vx, vy, floor2):
    """(phi3, phi4) from t = r - R and v; mirrors
    :func:`bridge.model.invariants.destination_terms`."""
    x3 = (vx * tx + vy * ty) / math.sqrt(max(tx * tx + ty * ty, floor2))
    x4 = math.sqrt(vx * vx + vy * vy)
    return x3, x4


@njit(cache=True, inline="always", error_model="numpy")
def log_input(a):
    """sign(a) log(1 + |a|); mirrors :func:`bridge.model.network.transform_inputs` (``log1p``)."""
    return math.copysign(math.log1p(abs(a)), a) if a != 0.0 else 0.0


@njit(cache=True, inline="always", error_model="numpy")
def velocity(w1, w2, c, s, v_max, speed_floor, speed_k):
    """The velocity activation at heading (c, s); mirrors
    :func:`bridge.model.network.velocity_activation` (speed_k <= 0: the paper's sigma, else
    :func:`bridge.model.network.speed_of` with slope speed_k).

    Returns:
        (ux, uy, z1, z2, |z|, small), small: |z|^2 < Z_TINY (forward, zero gradient).
    """
    z1, z2 = math.tanh(w1 / 5.0), math.tanh(w2 / 5.0)
    n2 = z1 * z1 + z2 * z2
    small = n2 < Z_TINY
    nrm = math.sqrt(max(n2, Z_TINY))
    if small:
        e1, e2 = 1.0, 0.0
    else:
        e1, e2 = z1 / nrm, z2 / nrm
    sg = 1.0 / (1.0 + math.exp(-nrm))
    if speed_k > 0.0:
        sg = speed_floor + (sg - 0.5) * speed_k
    l1, l2 = sg * e1, sg * e2
    return v_max * (c * l1 - s * l2), v_max * (s * l1 + c * l2), z1, z2, nrm, small


@njit(cache=True, inline="always", error_model="numpy")
def trapezoid(x, v, v_next, eps):
    """x + eps/2 (v + v_next), one coordinate; mirrors :func:`bridge.model.kinematics.integrate`
    (the move, and the own estimate rho of the loss)."""
    return x + 0.5 * eps * (v + v_next)


@njit(cache=True, inline="always", error_model="numpy")
def heading(vx, vy, c, s):
    """v/|v|, or the previous heading (c, s) at v = 0; mirrors
    :func:`bridge.model.kinematics.heading_of`."""
    sp = math.sqrt(vx * vx + vy * vy)
    if sp > 0.0:
        return vx / sp, vy / sp
    return c, s


@njit(cache=True, inline="always", error_model="numpy")
def phi0_terms(ux, uy, ox, oy, v_max, floor2):
    """phi0 at the own estimate and its gradient; mirrors the phi0 line of
    :func:`bridge.model.learner.loss_terms` (its gradient: autograd of it).

    Args:
        ux, uy: u = v(t + eps) of pass 1; ox, oy: rho - R.

    Returns:
        (phi0, dphi0/du x, y, dphi0/drho x, y).
    """
    o2 = ox * ox + oy * oy
    D = math.sqrt(max(o2, floor2))
    qx, qy = ux / v_max, uy / v_max
    one_minus = 1.0 - (qx * qx + qy * qy)
    phi0 = (qx * ox + qy * oy) / D + 1.0 / math.sqrt(one_minus)
    gam3 = one_minus**-1.5
    gux = ox / D / v_max + gam3 * qx / v_max
    guy = oy / D / v_max + gam3 * qy / v_max
    if o2 < floor2:
        grx, gry = qx / D, qy / D
    else:
        proj = (qx * ox + qy * oy) / (D * D * D)
        grx, gry = qx / D - proj * ox, qy / D - proj * oy
    return phi0, gux, guy, grx, gry


@njit(cache=True, inline="always", error_model="numpy")
def velocity_backward(gux, guy, c, s, z1, z2, nrm, small, v_max, speed_floor, speed_k):
    """dH/dw from g_u = dH/du, back through :func:`velocity` (the module docstring's
    derivation); mirrors autograd through :func:`bridge.model.network.velocity_activation`.

    Returns:
        (dH/dw1, dH/dw2).
    """
    gl1 = v_max * (c * gux + s * guy)
    gl2 = v_max * (-s * gux + c * guy)
    if small:
        gz1, gz2 = 0.0, 0.0
    else:
        e1, e2 = z1 / nrm, z2 / nrm
        sg = 1.0 / (1.0 + math.exp(-nrm))
        dot = e1 * gl1 + e2 * gl2
        a = sg * (1.0 - sg) * dot
        if speed_k > 0.0:
            a *= speed_k
            sg = speed_floor + (sg - 0.5) * speed_k
        bq = sg / nrm
        gz1 = a * e1 + bq * (gl1 - dot * e1)
        gz2 = a * e2 + bq * (gl2 - dot * e2)
    return gz1 * (1.0 - z1 * z1) / 5.0, gz2 * (1.0 - z2 * z2) / 5.0


# -- the equations over a block of particles (arrays) ------------------------------------

# Re-association lets LLVM vectorise the pair sums; NaN and inf keep their meaning.
SUMS = {"reassoc", "contract", "arcp"}

# Every function here that takes arrays loops over a block of particles itself: numba
# makes two atomic reference-count updates per array argument per call, even when it
# inlines the call, which with per-particle calls would cost more than the arithmetic.
# Scratch arrays are indexed by the particle's place in the
# block, q = i - lo; the per-particle code in between takes scalars only.


@njit(cache=True, fastmath=SUMS, error_model="numpy")
def input_sums(lo, hi, lrn, bod, nbr, model, out):
    """out[i - lo] = (sum psi1, sum psi2) of particle i over the bodies at t, lo <= i < hi;
    mirrors :func:`bridge.model.invariants.all_pairs` (the inputs' sums, at t)."""
    r, v = lrn.r, lrn.v
    bx, by, bvx, bvy = bod.x, bod.y, bod.vx, bod.vy
    offsets, neighbours = nbr.offsets, nbr.indices
    cutoff2, floor2 = model.cutoff2, model.floor2
    extent, floor = model.extent, model.floor
    for i in range(lo, hi):
        x, y, vx, vy = r[i, 0], r[i, 1], v[i, 0], v[i, 1]
        s1 = 0.0
        s2 = 0.0
        if model.use_list:
            for k in range(offsets[i], offsets[i + 1]):
                j = neighbours[k]
                dx, dy = x - bx[j], y - by[j]
                if dx * dx + dy * dy < cutoff2:
                    p1, p2, _, _, _, _, _, _ = pair(
                        dx, dy, vx - bvx[j], vy - bvy[j], floor2, extent, floor
                    )
                    s1 += p1
                    s2 += p2
        else:
            for j in range(bx.shape[0]):
                dx, dy = x - bx[j], y - by[j]
                keep = 0.0 if j == i else 1.0
                p1, p2, _, _, _, _, _, _ = pair(
                    dx, dy, vx - bvx[j], vy - bvy[j], floor2, extent, floor
                )
                s1 += keep * p1
                s2 += keep * p2
        out[i - lo, 0], out[i - lo, 1] = s1, s2


@njit(cache=True, fastmath=SUMS, error_model="numpy")
def loss_sums(lo, hi, rho, u, bod, nbr, model, out):
    """Pair sums of the loss of particle i at (rho, u) ``[block, 2]`` over the bodies'
    estimates (ex, ey), lo <= i < hi; mirrors :func:`bridge.model.invariants.all_pairs` as
    :func:`bridge.model.learner.loss_terms` calls it (and its gradient).

    out[i - lo] = (sum psi1, sum psi2, then their gradients: d/drho of sum psi1 (x, y),
    d/drho of sum psi2 (x, y), d/du of sum psi2 (x, y)).
    """
    ex, ey, bvx, bvy = bod.ex, bod.ey, bod.vx, bod.vy
    offsets, neighbours = nbr.offsets, nbr.indices
    cutoff2, floor2 = model.cutoff2, model.floor2
    extent, floor = model.extent, model.floor
    for i in range(lo, hi):
        q = i - lo
        px, py, ux, uy = rho[q, 0], rho[q, 1], u[q, 0], u[q, 1]
        t1 = t2 = a1x = a1y = a2x = a2y = a3x = a3y = 0.0
        if model.use_list:
            for k in range(offsets[i], offsets[i + 1]):
                j = neighbours[k]
                dx, dy = px - ex[j], py - ey[j]
                if dx * dx + dy * dy < cutoff2:
                    p1, p2, g1x, g1y, g2x, g2y, g3x, g3y = pair(
                        dx, dy, ux - bvx[j], uy - bvy[j], floor2, extent, floor
                    )
                    t1 += p1
                    t2 += p2
                    a1x += g1x
                    a1y += g1y
                    a2x += g2x
                    a2y += g2y
                    a3x += g3x
                    a3y += g3y
        else:
            for j in range(ex.shape[0]):
                dx, dy = px - ex[j], py - ey[j]
                keep = 0.0 if j == i else 1.0
                p1, p2, g1x, g1y, g2x, g2y, g3x, g3y = pair(
                    dx, dy, ux - bvx[j], uy - bvy[j], floor2, extent, floor
                )
                t1 += keep * p1
                t2 += keep * p2
                a1x += keep * g1x
                a1y += keep * g1y
                a2x += keep * g2x
                a2y += keep * g2y
                a3x += keep * g3x
                a3y += keep * g3y
        out[q, 0], out[q, 1], out[q, 2], out[q, 3] = t1, t2, a1x, a1y
        out[q, 4], out[q, 5], out[q, 6], out[q, 7] = a2x, a2y, a3x, a3y
