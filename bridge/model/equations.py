"""The model's equations compiled (numba): per particle on scalars, and the pair sums over
a block of particles. Each mirrors one reference function of the torch modules, which it
names; ``tests/test_kernels.py`` compares each with it (``test_equation_*``;
``tests/test_kinds.py`` the kinds' and walls'). The step that composes them, and the
derivation of its backward pass: :mod:`bridge.model.kernels`.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from bridge.core.jit import njit
from bridge.model.network import Z_TINY

#: the kind code of a wall segment, ``bridge.core.config.KINDS.index("wall")`` (MODEL.md
#: section 15; a test checks it). Not imported: config is no source of the build.
WALL = 3
#: The kinds path's arrays (MODEL.md section 15): code ``[m]`` int64, each body's kind (a
#: code of :data:`bridge.core.config.KINDS`; the learning particles, first, are cars: 0);
#: lam1, lam2, extent ``[4]`` float64, the kind table's columns
#: (:attr:`bridge.core.config.ModelConfig.kind_table`); walls ``[w, 4]`` segments
#: (x0, y0, x1, y1), model units.
Kinds = namedtuple("Kinds", ("code", "lam1", "lam2", "extent", "walls"))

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


# -- kinds of bodies and walls (MODEL.md section 15) -------------------------------------


@njit(cache=True, inline="always", error_model="numpy")
def closest_point(px, py, x0, y0, x1, y1):
    """The point of the segment (x0, y0)-(x1, y1) closest to (px, py) (the segment's start
    when it has no length); mirrors :func:`bridge.model.invariants.closest_points`."""
    ax, ay = x1 - x0, y1 - y0
    len2 = ax * ax + ay * ay
    t = ((px - x0) * ax + (py - y0) * ay) / len2 if len2 > 0.0 else 0.0
    t = min(max(t, 0.0), 1.0)
    return x0 + t * ax, y0 + t * ay


@njit(cache=True, inline="always", error_model="numpy")
def _weigh(acc, l1, l2, p):
    """acc += the pair terms p (:func:`pair`'s 8) weighted by their kind's lambda1, lambda2."""
    acc[0] += l1 * p[0]
    acc[1] += l2 * p[1]
    acc[2] += l1 * p[2]
    acc[3] += l1 * p[3]
    acc[4] += l2 * p[4]
    acc[5] += l2 * p[5]
    acc[6] += l2 * p[6]
    acc[7] += l2 * p[7]


@njit(cache=True, fastmath=SUMS, error_model="numpy")
def kind_sums(lo, hi, at, vel, first, bx, by, bvx, bvy, nbr, model, kinds, out):
    """The lambda-weighted pair sums of particles lo <= i < hi at position at[i - first] and
    velocity vel[i - first] over the bodies at (bx, by) moving (bvx, bvy), each with its
    kind's extent and lambdas, then over the walls at their closest points, at rest;
    mirrors :func:`bridge.model.invariants.kind_terms` (and its gradient, with each
    closest point a constant).

    out[i - lo] = (phi1, phi2, d phi1/d at (x, y), d phi2/d at (x, y), d phi2/d vel (x,
    y)): :func:`loss_sums`' columns, already weighted. With ``model.use_list`` the bodies
    are the neighbour list's and every body and wall at distance >= the cut-off is left out.
    """
    offsets, neighbours = nbr.offsets, nbr.indices
    code, lam1, lam2, ext, walls = kinds.code, kinds.lam1, kinds.lam2, kinds.extent, kinds.walls
    cutoff2, floor2, floor, use_list = model.cutoff2, model.floor2, model.floor, model.use_list
    acc = np.empty(8)
    for i in range(lo, hi):
        px, py = at[i - first, 0], at[i - first, 1]
        ux, uy = vel[i - first, 0], vel[i - first, 1]
        for c in range(8):
            acc[c] = 0.0
        count = offsets[i + 1] - offsets[i] if use_list else bx.shape[0]
        for t in range(count):
            j = neighbours[offsets[i] + t] if use_list else t
            dx, dy = px - bx[j], py - by[j]
            if (dx * dx + dy * dy < cutoff2) if use_list else j != i:
                k = code[j]
                p = pair(dx, dy, ux - bvx[j], uy - bvy[j], floor2, ext[k], floor)
                _weigh(acc, lam1[k], lam2[k], p)
        for s in range(walls.shape[0]):
            qx, qy = closest_point(px, py, walls[s, 0], walls[s, 1], walls[s, 2], walls[s, 3])
            dx, dy = px - qx, py - qy
            if not use_list or dx * dx + dy * dy < cutoff2:
                p = pair(dx, dy, ux, uy, floor2, ext[WALL], floor)
                _weigh(acc, lam1[WALL], lam2[WALL], p)
        for c in range(8):
            out[i - lo, c] = acc[c]


@njit(cache=True, error_model="numpy")
def input_sums_kinds(lo, hi, lrn, bod, nbr, model, kinds, out):
    """:func:`input_sums` with kinds and walls (MODEL.md section 15): out[i - lo, :2] =
    (phi1, phi2) at t, already weighted by each kind's lambdas (:func:`kind_sums`)."""
    kind_sums(lo, hi, lrn.r, lrn.v, 0, bod.x, bod.y, bod.vx, bod.vy, nbr, model, kinds, out)


@njit(cache=True, error_model="numpy")
def loss_sums_kinds(lo, hi, rho, u, bod, nbr, model, kinds, out):
    """:func:`loss_sums` with kinds and walls (MODEL.md section 15) at (rho, u) ``[block,
    2]`` over the bodies' estimates and the walls' closest points to rho, already weighted
    by each kind's lambdas (:func:`kind_sums`)."""
    kind_sums(lo, hi, rho, u, lo, bod.ex, bod.ey, bod.vx, bod.vy, nbr, model, kinds, out)


def uses_kinds(cfg, walls) -> bool:
    """Whether a step takes the kinds path (MODEL.md section 15): a kind of body felt
    otherwise than a car (``cfg.one_kind`` false), or at least one wall segment in
    ``walls`` (``[w, 4]`` or None); else the paper's one kind. Both kernels read it."""
    return not cfg.one_kind or (walls is not None and len(walls) > 0)


def kind_arrays(cfg, n: int, m: int, others_kind, walls, dtype) -> Kinds:
    """The kinds path's :class:`Kinds` for n learning particles and m other bodies.

    Args:
        cfg: the :class:`bridge.core.config.ModelConfig` (its ``kind_table``).
        others_kind: ``[m]`` codes of the other bodies, or None (all cars).
        walls: ``[w, 4]`` segments, or None (none).
        dtype: the walls' float type (the run's).
    """
    table = np.array(cfg.kind_table, np.float64)
    code = np.zeros(n + m, np.int64)
    if others_kind is not None and m:
        given = np.asarray(others_kind).reshape(-1)
        if len(given) != m or given.min() < 0 or given.max() >= len(table):
            raise ValueError(f"others_kind must be {m} codes in 0..{len(table) - 1}")
        code[n:] = given
    segs = np.zeros((0, 4), dtype) if walls is None else np.asarray(walls, dtype).reshape(-1, 4)
    return Kinds(code, table[:, 0].copy(), table[:, 1].copy(), table[:, 2].copy(), segs.copy())
