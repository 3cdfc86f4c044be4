"""Compiled fast path of the learning step (numba), with a hand-derived backward pass.

This module and :mod:`bridge.model.equations` re-implement every equation of
bridge/model/MODEL.md a second time: the torch modules
(:mod:`bridge.model.invariants`, :mod:`bridge.model.network`, :mod:`bridge.model.kinematics`,
:mod:`bridge.model.learner`) are the reference, differentiated by autograd and kept as the test
oracle. Each compiled equation names the reference function it mirrors, and
``tests/test_kernels.py`` compares each one with it (``test_equation_*``, to 1e-12
relative, 1e-10 for gradients). The whole step is compared with the reference to 1e-10
relative (scale max(1, |x|)) on 20 random inputs of 9 learners and 4 sensed bodies
(5 recurrence modes x 2 estimate orders x with/without the stabilisers; closest pairs
11-38 apart), on 15 with the study's options (speed floor, extent, gradient steps, 3
modes; one pair inside the extent), on coincident particles and a particle on its
destination, on pairs and destinations below the distance floor (5e-4 apart), at and near
|z| = 0, in float32 (to 1e-4), and threaded blocks are bit-identical to the serial step.

One call computes, for every particle in parallel, MODEL.md's four steps (the functions
without a module are :mod:`bridge.model.equations`'):

1. the inputs x(t): ``input_sums``, ``destination_inputs``, ``log_input``;
2. pass 1 (the forward pass with the parameters at t: :func:`_forward`, ``velocity``), the
   estimated next state (``trapezoid``), the loss there (``loss_sums``, ``phi0_terms``)
   and its gradient back to the outputs w (``velocity_backward``);
3. the update, back through the receivers: :func:`_rank_one_update` (elman, sync) or
   :func:`_settle_update` (settle-K), with the optional gradient clip;
4. pass 2 (the forward pass with the updated parameters, the same x and h_{t-1}), the
   kinematics (``trapezoid``, ``heading``) and the hidden state to carry;

and it makes grad_norm the new parameters' finiteness certificate (:func:`_certify`).

The pair kernel (``equations.pair``) is written once; the all-pairs and the neighbour-list
mappers differ only in which body indices they visit. Nothing here allocates an N x M
array. Arguments travel in named structures (:class:`Model`, :class:`Net`,
:class:`Learners`, :class:`Bodies`, :class:`NeighbourCSR`, :class:`Outputs`,
:class:`Scratch`), so a swapped argument fails numba's typing instead of computing.

Derivation of the backward pass (per particle; ``g_x`` is dH/dx):
    g_u = dH/du + eps/2 dH/drho                        (rho = r + eps/2 (v + u))
    g_loc = v_max Rot(o)^T g_u                          (u = v_max Rot(o) loc)
    g_z = s(1-s)(g_loc.e) e + s/|z| (g_loc - (g_loc.e) e)   (loc = s e, s = sigmoid|z|,
                                                           e = z/|z|; 0 where |z| ~ 0)
    g_w = g_z (1 - z^2)/5                               (z = tanh(w/5))
and then through the receivers of each recurrence mode (ReLU: mask a > 0). With a speed
floor below 0.5 the speed is S = floor + k (s - 1/2) (:func:`bridge.model.network.speed_of`):
s(1-s) becomes k s(1-s) and s/|z| becomes S/|z|. With ``grad_steps`` > 1, steps 2 and 3
repeat (:func:`_learn`) from the parameters the last one wrote; the size-aware pair terms
(``extent`` > 0) are :func:`~bridge.model.equations.pair_gap`.
"""

from __future__ import annotations

import functools
import math
from collections import namedtuple

import numpy as np

from bridge.core import jit as aot
from bridge.core.jit import njit, prange
from bridge.model.equations import (
    SUMS,
    destination_inputs,
    heading,
    input_sums,
    input_sums_kinds,
    kind_arrays,
    log_input,
    loss_sums,
    loss_sums_kinds,
    phi0_terms,
    trapezoid,
    uses_kinds,
    velocity,
    velocity_backward,
)
from bridge.model.network import N_HIDDEN, N_INPUTS, N_RECEIVERS, N_SENDERS, speed_slope

MODE_ELMAN, MODE_SYNC, MODE_SETTLE = 0, 1, 2
# Below this many pairs a step is too short for threads to pay, and on a loaded machine
# their spin-waits cost more than the step.
PARALLEL_PAIRS = 40_000
BLOCK = 64  # particles per task of the threaded step (its scratch stays in cache)
_NO_OFFSETS, _NO_NEIGHBOURS = np.zeros(1, np.int64), np.zeros(0, np.int64)
_NH, _NI, _NR, _NS = N_HIDDEN, N_INPUTS, N_RECEIVERS, N_SENDERS
assert _NS % 4 == 0  # _row_dot sums the senders in four interleaved parts

#: The step's scalars. lam1, lam2, eta, eps, v_max: MODEL.md's; floor, floor2: the distance
#: floor and its square; shift: eps for first-order estimates of the others, 0 for zeroth
#: order; mode, K: from :func:`mode_code`; log_inputs: the log1p stabiliser; clip: gradient
#: cap (<= 0: none); use_list: visit the neighbour list (else every body); cutoff2: its
#: squared radius; the options (ModelConfig): speed_floor and speed_k, the slope of
#: :func:`bridge.model.network.speed_of` (<= 0: the paper's sigma); extent (0: centre
#: distances); grad_steps.
Model = namedtuple(
    "Model",
    "lam1 lam2 eta eps v_max floor floor2 shift mode K log_inputs clip use_list cutoff2 "
    "speed_floor speed_k extent grad_steps",
)
#: Parameters and hidden state: W ``[n, 26, 28]``, b ``[n, 26]``, h ``[n, 24]``.
Net = namedtuple("Net", ("W", "b", "h"))
#: The learning particles at t: r, v, heading, dest ``[n, 2]``.
Learners = namedtuple("Learners", ("r", "v", "heading", "dest"))
#: Every body (particles first) as contiguous ``[m]`` arrays, so the pair loops vectorise:
#: positions x, y and velocities vx, vy at t, the loss's estimates ex, ey of the positions.
Bodies = namedtuple("Bodies", ("x", "y", "vx", "vy", "ex", "ey"))
#: The neighbour list in CSR form: particle i's bodies are indices[offsets[i]:offsets[i+1]].
NeighbourCSR = namedtuple("NeighbourCSR", ("offsets", "indices"))
#: What the step writes, the fields of :class:`bridge.model.learner.StepOutput`.
Outputs = namedtuple(
    "Outputs", ("W", "b", "h", "v_next", "r_next", "heading_next", "inputs", "loss", "grad_norm")
)
#: Per-block work arrays, indexed by the particle's place in the block q = i - lo:
#: ys ``[block, K+1, 26]`` receiver pre-activations and ss ``[block, K+1, 28]`` senders of
#: each update; xn ``[block, 4]`` the network's inputs; sums ``[block, 8]`` pair sums;
#: w, rho, u, gw ``[block, 2]``; act ``[block, 4]`` (z1, z2, |z|, small) of pass 1.
Scratch = namedtuple("Scratch", ("ys", "ss", "xn", "sums", "w", "rho", "u", "act", "gw"))


@aot.intrinsic
def _row_dot(typingctx, W, i, k, ss, q, srow):
    """W[i, k] . ss[q, srow] over the _NS senders in float64, as four partial sums, each a
    chain of fused multiply-adds: a_l = fma(W[.., 4m + l], ss[.., 4m + l], a_l) for m = 0,
    1, ... from a_l = 0, then (a0 + a1) + (a2 + a3).

    Operation for operation that is a scalar loop of four interleaved sums (one 28-term
    chain is latency-bound), so the bits are that loop's (tested); here the four sums are
    the lanes of one vector, where LLVM keeps the loop scalar with two loads per
    multiply-add (numba leaves LLVM's SLP vectoriser off; turned on for everything, it
    changes other kernels' bits).

    Args:
        W: ``[n, _NR, _NS]`` float64, or float32 (``--dtype float32``: widened, as the
            scalar loop's products were); ss: ``[block, rows, _NS]`` float64 scratch; both
            C-contiguous. i, k, q, srow: integer indices.
    """
    from llvmlite import ir
    from numba.core import cgutils, types
    from numba.core.errors import TypingError

    if not (
        all(isinstance(a, types.Array) and a.layout == "C" and a.ndim == 3 for a in (W, ss))
        and W.dtype in (types.float32, types.float64)
        and ss.dtype == types.float64
    ):
        raise TypingError("_row_dot takes C-contiguous 3-d arrays: float32/64 W, float64 ss")

    def codegen(context, builder, sig, args):
        f8 = ir.VectorType(ir.DoubleType(), 4)
        rows = []
        for a, inds in ((0, (1, 2)), (3, (4, 5))):  # W[i, k, :] and ss[q, srow, :]
            ty = sig.args[a]
            at = [context.cast(builder, args[j], sig.args[j], types.intp) for j in inds]
            first = cgutils.get_item_pointer(
                context,
                builder,
                ty,
                context.make_array(ty)(context, builder, args[a]),
                [*at, context.get_constant(types.intp, 0)],
            )
            lanes = ir.VectorType(context.get_value_type(ty.dtype), 4)
            # aligned to one element only: a row need not start on a 32-byte boundary
            rows.append(
                (builder.bitcast(first, lanes.as_pointer()), context.get_abi_sizeof(lanes.element))
            )
        fma = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(f8, [f8] * 3), "llvm.fma.v4f64"
        )
        acc = ir.Constant(f8, [0.0] * 4)
        for m in range(_NS // 4):
            at = [context.get_constant(types.intp, m)]
            w, x = (builder.load(builder.gep(row, at), align=size) for row, size in rows)
            if w.type != f8:  # float32 W
                w = builder.fpext(w, f8)
            acc = builder.call(fma, [w, x, acc])
        a0, a1, a2, a3 = (
            builder.extract_element(acc, context.get_constant(types.int32, j)) for j in range(4)
        )
        return builder.fadd(builder.fadd(a0, a1), builder.fadd(a2, a3))

    return types.float64(W, i, k, ss, q, srow), codegen


@njit(cache=True, error_model="numpy", fastmath=SUMS)
def _receivers(net, lo, hi, ss, srow, klo, khi, ys, yrow):
    """ys[q, yrow, k] = b[i, k] + W[i, k] . ss[q, srow] for klo <= k < khi, lo <= i < hi;
    mirrors ``bridge.model.network._receive`` (one synchronous update of receivers)."""
    W, b = net.W, net.b
    for i in range(lo, hi):
        q = i - lo
        for k in range(klo, khi):
            ys[q, yrow, k] = b[i, k] + _row_dot(W, i, k, ss, q, srow)


@njit(cache=True, error_model="numpy")
def _senders(lo, hi, xn, ys, yrow, ss, srow):
    """ss[q, srow] = (x, h) with the hidden state h = ReLU(ys[q, yrow, :24])."""
    for q in range(hi - lo):
        for j in range(_NI):
            ss[q, srow, j] = xn[q, j]
        for j in range(_NH):
            ss[q, srow, _NI + j] = max(ys[q, yrow, j], 0.0)


@njit(cache=True, error_model="numpy")
def _forward(net, lo, hi, model, scr):
    """Forward pass of particles lo <= i < hi from the inputs scr.xn and h_prev = net.h:
    the outputs w into scr.w; mirrors :func:`bridge.model.network.forward`. Fills the caches
    scr.ys and scr.ss the update reads:

    elman: ss[0] = (x, h_prev) -> ys[0][:24] hidden pre-activation; ss[1] = (x, h) ->
    ys[1][24:] outputs. sync: ss[0] = (x, h_prev) -> ys[0]. settle-K: ss[k] = (x, h^k),
    h^0 = 0, ys[k] = W ss[k] + b, k < K.

    Returns:
        the cache row holding the new hidden pre-activation.
    """
    h, mode, K = net.h, model.mode, model.K
    xn, ys, ss, w = scr.xn, scr.ys, scr.ss, scr.w
    n = hi - lo
    # rows and bounds as int64, not constants: numba compiles a function once per
    # distinct literal argument (four _receivers for four call sites)
    _0, _1, _H, _R = np.int64(0), np.int64(1), np.int64(_NH), np.int64(_NR)
    if mode == MODE_SETTLE:
        for q in range(n):
            for j in range(_NI):
                ss[q, 0, j] = xn[q, j]
            for j in range(_NH):
                ss[q, 0, _NI + j] = 0.0
        for k in range(K):
            _receivers(net, lo, hi, ss, k, _0, _R, ys, k)
            _senders(lo, hi, xn, ys, k, ss, k + 1)
        out, hrow = K - 1, K - 1
    else:
        for q in range(n):
            for j in range(_NI):
                ss[q, 0, j] = xn[q, j]
            for j in range(_NH):
                ss[q, 0, _NI + j] = h[lo + q, j]
        if mode == MODE_ELMAN:
            _receivers(net, lo, hi, ss, _0, _0, _H, ys, _0)
            _senders(lo, hi, xn, ys, _0, ss, _1)
            _receivers(net, lo, hi, ss, _1, _H, _R, ys, _1)
            out, hrow = 1, 0
        else:
            _receivers(net, lo, hi, ss, _0, _0, _R, ys, _0)
            out, hrow = 0, 0
    for q in range(n):
        w[q, 0], w[q, 1] = ys[q, out, _NH], ys[q, out, _NH + 1]
    return hrow


@njit(cache=True, error_model="numpy", fastmath=SUMS)
def _rank_one_update(net, lo, hi, model, scr, out):
    """Gradient step of elman and sync particles, given scr.gw = dH/dw ``[block, 2]``;
    mirrors autograd of :func:`bridge.model.network.forward` in
    :func:`bridge.model.learner.gradients`,
    then :func:`bridge.model.learner.clip_gradients` and Q - eta dH/dQ of
    :func:`bridge.model.learner.step`. Writes out.W, out.b, out.grad_norm.

    Every row of dH/dW is rank one: g_k times the senders the row saw (ss[0], or ss[1]
    for elman's outputs), with g_k = dH/d(pre-activation) = dH/db_k: outputs gw;
    elman hidden k: (W_oh^T gw)_k where its pre-activation ys[0, k] > 0; sync hidden: 0
    (they do not reach this step's outputs). So dH/dW is never built.
    """
    W, b, mode, eta, clip = net.W, net.b, model.mode, model.eta, model.clip
    ys, ss, gw = scr.ys, scr.ss, scr.gw
    W_out, b_out, gnorm = out.W, out.b, out.grad_norm
    # the rows' length as a runtime value: LLVM unrolls the loop over a row's 28 senders
    # into scalar code when it knows that length, and vectorises it when it does not
    # (numba leaves LLVM's SLP vectoriser off)
    ns = ss.shape[2]
    g = np.empty(_NR)
    for i in range(lo, hi):
        q = i - lo
        g_w1, g_w2 = gw[q, 0], gw[q, 1]
        g[_NH], g[_NH + 1] = g_w1, g_w2
        for k in range(_NH):
            if mode == MODE_ELMAN and ys[q, 0, k] > 0.0:
                g[k] = W[i, _NH, _NI + k] * g_w1 + W[i, _NH + 1, _NI + k] * g_w2
            else:
                g[k] = 0.0
        hid2 = 0.0
        for j in range(_NS):
            hid2 += ss[q, 0, j] * ss[q, 0, j]
        out2 = hid2
        if mode == MODE_ELMAN:
            out2 = 0.0
            for j in range(_NS):
                out2 += ss[q, 1, j] * ss[q, 1, j]
        norm2 = 0.0
        for k in range(_NR):
            norm2 += g[k] * g[k] * (1.0 + (hid2 if k < _NH else out2))
        norm = math.sqrt(norm2)
        scale = min(1.0, clip / norm) if clip > 0.0 and norm > clip else 1.0
        for k in range(_NR):
            row = 1 if mode == MODE_ELMAN and k >= _NH else 0
            # eta ((g_k x_j) scale) computed as (eta (g_k scale)) x_j, which is what LLVM
            # made of the former (reassoc): the same bits, the scalar out of the loop
            descent = eta * (g[k] * scale)
            b_out[i, k] = b[i, k] - descent
            for j in range(ns):
                W_out[i, k, j] = W[i, k, j] - descent * ss[q, row, j]
        gnorm[i] = norm


@njit(cache=True, error_model="numpy", fastmath=SUMS)
def _settle_update(net, lo, hi, model, scr, out):
    """Gradient step of settle-K particles, given scr.gw = dH/dw ``[block, 2]``: dH/dW and
    dH/db back through the K updates; mirrors what :func:`_rank_one_update` does for the
    carried-state modes. Writes out.W, out.b, out.grad_norm."""
    W, b, K, eta, clip = net.W, net.b, model.K, model.eta, model.clip
    ys, ss, gw = scr.ys, scr.ss, scr.gw
    W_out, b_out, gnorm = out.W, out.b, out.grad_norm
    gW = np.empty((_NR, _NS))
    ns = ss.shape[2]  # a runtime length: the loops over it vectorise (_rank_one_update)
    gb = np.empty(_NR)
    gy = np.empty(_NR)
    nxt = np.empty(_NR)
    for i in range(lo, hi):
        q = i - lo
        # (loops, not slice assignment: numba's array-from-array slice assignment compiles
        # a formatted shape-mismatch error, seconds of the first run's compile)
        for r in range(_NR):
            gb[r] = 0.0
            gy[r] = 0.0
            for j in range(ns):
                gW[r, j] = 0.0
        gy[_NH], gy[_NH + 1] = gw[q, 0], gw[q, 1]
        for k in range(K - 1, -1, -1):
            for r in range(_NR):
                if gy[r] != 0.0:
                    gb[r] += gy[r]
                    for j in range(ns):
                        gW[r, j] += gy[r] * ss[q, k, j]
            if k == 0:
                break
            for hj in range(_NR):
                nxt[hj] = 0.0
            for hj in range(_NH):
                if ys[q, k - 1, hj] > 0.0:
                    acc = 0.0
                    for r in range(_NR):
                        acc += W[i, r, _NI + hj] * gy[r]
                    nxt[hj] = acc
            for r in range(_NR):
                gy[r] = nxt[r]
        # |dH/dW|^2 + |dH/db|^2, re-associated: one serial chain of 754 adds is slow
        acc = 0.0
        for r in range(_NR):
            acc += gb[r] * gb[r]
            for j in range(_NS):
                acc += gW[r, j] * gW[r, j]
        norm = math.sqrt(acc)
        scale = min(1.0, clip / norm) if clip > 0.0 and norm > clip else 1.0
        for r in range(_NR):
            b_out[i, r] = b[i, r] - eta * (gb[r] * scale)
            for j in range(ns):
                W_out[i, r, j] = W[i, r, j] - eta * (gW[r, j] * scale)
        gnorm[i] = norm


# -- the step ----------------------------------------------------------------------------


@njit(cache=True, fastmath={"reassoc", "contract"})
def finite(a) -> bool:
    """Every element of the contiguous array ``a`` is finite (the loop's check, and the
    step's certificate)."""
    # x * 0 is 0 for every finite x and NaN for inf or NaN; the sum vectorises
    flat = a.reshape(-1)
    acc = 0.0
    for k in range(flat.size):
        acc += flat[k] * 0.0
    return acc == 0.0


@njit(cache=True)
def all_finite(a, b, c, d, e, f) -> bool:
    """Every element of six contiguous arrays is finite (the loop's check of a step)."""
    return finite(a) and finite(b) and finite(c) and finite(d) and finite(e) and finite(f)


@njit(cache=True, error_model="numpy")
def _certify(out, lo, hi):
    """Make out.grad_norm the certificate of the new parameters of particles lo <= i < hi:
    unchanged where W[i] and b[i] are finite, NaN where one is not. One pass over the
    block's rows in the step, while they are in cache: the loop then checks grad_norm,
    not all of W again (most of the state: at 10^5 cars, hundreds of MB). Per particle
    only if the block fails."""
    W, b = out.W, out.b
    if finite(W[lo:hi]) and finite(b[lo:hi]):
        return
    for i in range(lo, hi):
        if not (finite(W[i]) and finite(b[i])):
            out.grad_norm[i] = math.nan


@njit(cache=True, fastmath=SUMS, error_model="numpy")
def _learn(net, lo, hi, lrn, bod, nbr, model, scr, out, kinds, first):
    """Steps 2 and 3 of MODEL.md for particles lo <= i < hi, from the network inputs scr.xn
    and the parameters ``net``: pass 1, the estimated next state, the loss there (written
    to out.loss when ``first``), dH/dw and the update into out.W, out.b, out.grad_norm
    (in place when ``net`` holds out's arrays: each particle's gradient is complete
    before its rows are written). ``kinds``: :class:`~bridge.model.equations.Kinds`, or
    None for the one kind (then numba prunes the kinds' code before compiling it)."""
    r, v, hd, dest = lrn.r, lrn.v, lrn.heading, lrn.dest
    sums, w, rho, u, act, gw = scr.sums, scr.w, scr.rho, scr.u, scr.act, scr.gw
    loss = out.loss
    lam1, lam2, eps, v_max, floor2 = model.lam1, model.lam2, model.eps, model.v_max, model.floor2
    sf, sk = model.speed_floor, model.speed_k
    _forward(net, lo, hi, model, scr)
    for i in range(lo, hi):
        q = i - lo
        ux, uy, z1, z2, nrm, small = velocity(w[q, 0], w[q, 1], hd[i, 0], hd[i, 1], v_max, sf, sk)
        u[q, 0], u[q, 1] = ux, uy
        act[q, 0], act[q, 1], act[q, 2], act[q, 3] = z1, z2, nrm, 1.0 if small else 0.0
        rho[q, 0] = trapezoid(r[i, 0], v[i, 0], ux, eps)
        rho[q, 1] = trapezoid(r[i, 1], v[i, 1], uy, eps)
    if kinds is None:
        loss_sums(lo, hi, rho, u, bod, nbr, model, sums)
    else:
        loss_sums_kinds(lo, hi, rho, u, bod, nbr, model, kinds, sums)
    for i in range(lo, hi):
        q = i - lo
        ux, uy = u[q, 0], u[q, 1]
        phi0, gux, guy, grx, gry = phi0_terms(
            ux, uy, rho[q, 0] - dest[i, 0], rho[q, 1] - dest[i, 1], v_max, floor2
        )
        t1, t2 = sums[q, 0], sums[q, 1]
        grx += lam1 * sums[q, 2] + lam2 * sums[q, 4]
        gry += lam1 * sums[q, 3] + lam2 * sums[q, 5]
        gux += lam2 * sums[q, 6]
        guy += lam2 * sums[q, 7]
        if first:
            loss[i, 1], loss[i, 2], loss[i, 3] = phi0, lam1 * t1, lam2 * t2
            loss[i, 0] = phi0 + lam1 * t1 + lam2 * t2
        gux += 0.5 * eps * grx
        guy += 0.5 * eps * gry
        gw[q, 0], gw[q, 1] = velocity_backward(
            gux,
            guy,
            hd[i, 0],
            hd[i, 1],
            act[q, 0],
            act[q, 1],
            act[q, 2],
            act[q, 3] != 0.0,
            v_max,
            sf,
            sk,
        )
    if model.mode == MODE_SETTLE:
        _settle_update(net, lo, hi, model, scr, out)
    else:
        _rank_one_update(net, lo, hi, model, scr, out)


@njit(cache=True, fastmath=SUMS, error_model="numpy")
def _particles(lo, hi, net, lrn, bod, nbr, model, out, later, kinds):
    """One step of MODEL.md for particles lo <= i < hi (see :func:`bridge.model.learner.step`),
    in MODEL.md's four steps over the block (the module docstring maps them). ``later``:
    the outputs of gradient steps 2.. (out's arrays but for a scratch grad_norm), or None
    with one gradient step: then numba prunes that code before compiling it. ``kinds``:
    :class:`~bridge.model.equations.Kinds` (the sums come weighted: model.lam1 = lam2 =
    1), or None for the one kind (pruned likewise)."""
    n = hi - lo
    K = model.K
    scr = Scratch(
        np.empty((n, K + 1, _NR)),
        np.empty((n, K + 1, _NS)),
        np.empty((n, _NI)),
        np.empty((n, 8)),
        np.empty((n, 2)),
        np.empty((n, 2)),
        np.empty((n, 2)),
        np.empty((n, 4)),
        np.empty((n, 2)),
    )
    r, v, hd, dest = lrn.r, lrn.v, lrn.heading, lrn.dest
    xn, sums, w, inputs = scr.xn, scr.sums, scr.w, out.inputs
    lam1, lam2, eps, v_max, floor2 = model.lam1, model.lam2, model.eps, model.v_max, model.floor2
    # step 1: the inputs x(t)
    if kinds is None:
        input_sums(lo, hi, lrn, bod, nbr, model, sums)
    else:
        input_sums_kinds(lo, hi, lrn, bod, nbr, model, kinds, sums)
    for i in range(lo, hi):
        q = i - lo
        x1, x2 = lam1 * sums[q, 0], lam2 * sums[q, 1]
        x3, x4 = destination_inputs(
            r[i, 0] - dest[i, 0], r[i, 1] - dest[i, 1], v[i, 0], v[i, 1], floor2
        )
        inputs[i, 0], inputs[i, 1], inputs[i, 2], inputs[i, 3] = x1, x2, x3, x4
        xn[q, 0], xn[q, 1], xn[q, 2], xn[q, 3] = x1, x2, x3, x4
        if model.log_inputs:
            for k in range(2):
                xn[q, k] = log_input(xn[q, k])
    # steps 2 and 3: pass 1, the loss at the estimated next state, the update (repeated
    # grad_steps times, each from the parameters the last left, updating out in place)
    _learn(net, lo, hi, lrn, bod, nbr, model, scr, out, kinds, True)
    if later is not None:
        after = Outputs(*later)
        for _ in range(1, model.grad_steps):
            _learn(Net(out.W, out.b, net.h), lo, hi, lrn, bod, nbr, model, scr, after, kinds, False)
    # step 4: pass 2 with the updated parameters, the same x and h_prev; the kinematics
    hrow = _forward(Net(out.W, out.b, net.h), lo, hi, model, scr)
    ys, v_next, r_next, hd_next, h_out = scr.ys, out.v_next, out.r_next, out.heading_next, out.h
    for i in range(lo, hi):
        q = i - lo
        c, s = hd[i, 0], hd[i, 1]
        nx, ny, _, _, _, _ = velocity(
            w[q, 0], w[q, 1], c, s, v_max, model.speed_floor, model.speed_k
        )
        v_next[i, 0], v_next[i, 1] = nx, ny
        r_next[i, 0] = trapezoid(r[i, 0], v[i, 0], nx, eps)
        r_next[i, 1] = trapezoid(r[i, 1], v[i, 1], ny, eps)
        hd_next[i, 0], hd_next[i, 1] = heading(nx, ny, c, s)
        for j in range(_NH):
            h_out[i, j] = max(ys[q, hrow, j], 0.0) if model.mode != MODE_SETTLE else 0.0


@njit(cache=True, error_model="numpy")
def _bodies(br, bv, shift):
    """Every body as contiguous coordinate arrays and the loss's estimates of the others'
    positions x + shift vx, y + shift vy; mirrors :func:`bridge.model.kinematics.estimate_others`
    (shift = eps: first order; 0: zeroth order)."""
    m, dt = br.shape[0], br.dtype
    bx, by, bvx, bvy = np.empty(m, dt), np.empty(m, dt), np.empty(m, dt), np.empty(m, dt)
    for j in range(m):
        bx[j], by[j], bvx[j], bvy[j] = br[j, 0], br[j, 1], bv[j, 0], bv[j, 1]
    if shift == 0.0:
        return Bodies(bx, by, bvx, bvy, bx, by)
    ex, ey = np.empty(m, dt), np.empty(m, dt)
    for j in range(m):
        ex[j], ey[j] = bx[j] + shift * bvx[j], by[j] + shift * bvy[j]
    return Bodies(bx, by, bvx, bvy, ex, ey)


@njit(cache=True, inline="always", error_model="numpy")
def _named(net, lrn, nbr, model, out):
    """The structures from plain tuples in the order of their fields. numba types a plain
    tuple of arrays and numbers in C but a named one in Python (a cost on every call); a
    structure passed in another's place fails here on its field
    count (3, 4, 2, 13, 9)."""
    return Net(*net), Learners(*lrn), NeighbourCSR(*nbr), Model(*model), Outputs(*out)


@njit(cache=True, error_model="numpy")
def step_serial(net, lrn, br, bv, nbr, model, out, later=None, kinds=None):
    """All particles, one thread.

    Args:
        net: :class:`Net` at t; lrn: :class:`Learners` ``[n, 2]``; br, bv ``[m, 2]`` every
            body (particles first); nbr: :class:`NeighbourCSR` (read when
            ``model.use_list``); model: :class:`Model`; out: :class:`Outputs` to write;
            each structure as ``tuple(structure)`` (see :func:`_named`).
        later: with ``model.grad_steps`` > 1, :class:`Outputs` of the later gradient
            steps (out's arrays, a scratch ``grad_norm`` ``[n]``); None otherwise.
        kinds: :class:`~bridge.model.equations.Kinds` for kinds and walls (then
            model.lam1 = lam2 = 1); None: the one kind.
    """
    net, lrn, nbr, model, out = _named(net, lrn, nbr, model, out)
    bod = _bodies(br, bv, model.shift)
    n = lrn.r.shape[0]
    # (lo as a variable: a literal 0 would compile _particles a second time)
    for lo in range(0, n, BLOCK):
        _particles(lo, min(n, lo + BLOCK), net, lrn, bod, nbr, model, out, later, kinds)
    _certify(out, 0, n)  # one pass over every row: they are in cache at this n


@njit(cache=True, parallel=True, error_model="numpy")
def _blocks(net, lrn, bod, nbr, model, out, later, kinds):
    n = lrn.r.shape[0]
    for c in prange((n + BLOCK - 1) // BLOCK):
        lo, hi = c * BLOCK, min(n, (c + 1) * BLOCK)
        _particles(lo, hi, net, lrn, bod, nbr, model, out, later, kinds)
        _certify(out, lo, hi)


@njit(cache=True, error_model="numpy")
def step_parallel(net, lrn, br, bv, nbr, model, out, later=None, kinds=None):
    """All particles over numba's threads, in blocks (particles are independent, so the
    result does not depend on the threads: deterministic). Arguments as
    :func:`step_serial`."""
    net, lrn, nbr, model, out = _named(net, lrn, nbr, model, out)
    # (built here, not in the threaded loop's function: numba's parfor lowering cannot
    # name a namedtuple made inside the function it parallelises)
    _blocks(net, lrn, _bodies(br, bv, model.shift), nbr, model, out, later, kinds)


def mode_code(recurrence: str) -> tuple[int, int]:
    """(mode, K) for the kernel; elman and sync use K = 1 (cache rows 0..1)."""
    if recurrence == "elman":
        return MODE_ELMAN, 1
    if recurrence == "sync":
        return MODE_SYNC, 1
    return MODE_SETTLE, int(recurrence.split("-")[1])


@functools.lru_cache(maxsize=64)  # a run asks for the same one every step
def model_of(cfg, use_list: bool, cutoff2: float) -> Model:
    """The kernel's :class:`Model` from a :class:`bridge.core.config.ModelConfig`."""
    mode, K = mode_code(cfg.recurrence)
    floor = float(cfg.distance_floor)
    paper_speed = cfg.speed_floor == 0.5
    return Model(
        lam1=float(cfg.lambda1),
        lam2=float(cfg.lambda2),
        eta=float(cfg.eta),
        eps=float(cfg.eps),
        v_max=float(cfg.v_max),
        floor=floor,
        floor2=floor * floor,
        shift=float(cfg.eps) if cfg.order == 1 else 0.0,
        mode=mode,
        K=K,
        log_inputs=cfg.inputs == "log1p",
        clip=-1.0 if cfg.grad_clip is None else float(cfg.grad_clip),
        use_list=use_list,
        cutoff2=cutoff2,
        speed_floor=float(cfg.speed_floor),
        speed_k=-1.0 if paper_speed else speed_slope(float(cfg.speed_floor)),
        extent=float(cfg.extent),
        grad_steps=int(cfg.grad_steps),
    )


def has_built_step(cfg) -> bool:
    """Whether the install's build (:mod:`bridge.core.jit`) has the serial step of ``cfg``: a
    float64 run of one gradient step (the threaded step is never built)."""
    return cfg.dtype == "float64" and cfg.grad_steps == 1 and aot.compiled() is not None


# fmt: off
def step_outputs(W, b, h, r, v, heading, dest, sensed_r, sensed_v, cfg,
                 neighbours=None, key=None, buffers=None, kinds=None, walls=None) -> Outputs:
    # fmt: on
    """Run the compiled step on numpy arrays.

    Args:
        W, b, h: ``[n, 26, 28]``, ``[n, 26]``, ``[n, 24]`` parameters and hidden state.
        r, v, heading, dest: ``[n, 2]`` the learning particles at t (model units).
        sensed_r, sensed_v: ``[m, 2]`` the other bodies they sense.
        cfg: the :class:`bridge.core.config.ModelConfig`.
        neighbours: a :class:`bridge.model.neighbours.NeighbourList` when ``cfg.cutoff`` is set.
        key: identity of the bodies (ids), so the list is rebuilt when they change.
        buffers: optional ``(W, b, h)`` arrays to write the new parameters into (the
            caller guarantees nobody else holds them); fresh arrays otherwise. At large n
            the page faults of fresh arrays cost more than the step itself.
        kinds: ``[m]`` the sensed bodies' codes of :data:`bridge.core.config.KINDS`, or
            None (all cars); walls: ``[w, 4]`` segments (x0, y0, x1, y1), or None. With
            ``cfg.one_kind`` and no wall the step is the paper's one kind (MODEL.md
            section 15), and may run ahead of time; the kinds path is JIT-compiled.

    Returns:
        :data:`Outputs`: the fields of :class:`bridge.model.learner.StepOutput`, in its order.
    """
    dt = np.float64 if cfg.dtype == "float64" else np.float32
    r, v, hd, dest = (np.ascontiguousarray(a, dtype=dt) for a in (r, v, heading, dest))
    if len(sensed_r):
        br = np.concatenate((r, np.asarray(sensed_r, dt).reshape(-1, 2)))
        bv = np.concatenate((v, np.asarray(sensed_v, dt).reshape(-1, 2)))
    else:
        br, bv = r, v
    W, b, h = (np.ascontiguousarray(a, dtype=dt) for a in (W, b, h))
    n = len(r)
    if cfg.cutoff is not None:
        offsets, nbrs = neighbours.lists(br, bv, n, key)
        use_list, cutoff2 = True, float(cfg.cutoff) ** 2
    else:
        offsets, nbrs = _NO_OFFSETS, _NO_NEIGHBOURS
        use_list, cutoff2 = False, math.inf
    fresh = buffers is None or buffers[0].shape != W.shape or buffers[0].dtype != W.dtype
    if fresh or not all(a.flags.c_contiguous for a in buffers):
        buffers = (np.empty_like(W), np.empty_like(b), np.empty_like(h))
    # W, b, h, then v_next, r_next, heading_next, inputs, loss, grad_norm
    out = Outputs(*buffers, *(np.empty((n, k), dt) for k in (2, 2, 2, 4, 4)), np.empty(n, dt))
    later = None  # (one gradient step: the kernel compiled without the later ones)
    if cfg.grad_steps > 1:
        later = tuple(out._replace(grad_norm=np.empty(n, dt)))
    model, table = model_of(cfg, use_list, cutoff2), None
    if uses_kinds(cfg, walls):  # the sums come weighted
        table = kind_arrays(cfg, n, len(br) - n, kinds, walls, dt)
        model = model._replace(lam1=1.0, lam2=1.0)
    serial = n * len(br) < PARALLEL_PAIRS
    # the build's one signature: every argument float64 (int64 lists), C-contiguous
    if serial and table is None and has_built_step(cfg):
        aot.compiled().step_serial(W, b, h, r, v, hd, dest, br, bv, offsets, nbrs, *model, *out)
    else:
        kernel = step_serial if serial else step_parallel
        if not kernel.signatures:  # its first call in this process: it may compile now,
            aot.announce([kernel])  # mid-run for the threaded step once SUMO's cars join
        net, lrn, nbr = (W, b, h), (r, v, hd, dest), (offsets, nbrs)  # Net, Learners, CSR
        kernel(net, lrn, br, bv, nbr, tuple(model), tuple(out), later, table)
    return out
