"""Neighbour list: the opt-in cut-off mapper over the same pair kernel.

With a cut-off ``rc`` the pair sums skip every pair at distance >= rc (checked exactly in
the kernel, at r for the inputs and at the estimates rho for the loss), so results do not
depend on when the list was rebuilt. The list holds the pairs within ``rc + skin`` and is
rebuilt when it could miss one: when twice the largest displacement since the build plus
the largest estimate offset (eps * (v_max + fastest body)) reaches the skin.

Error bound (documented in the README): every omitted pair has d >= rc, so it changes
    phi1 by at most lambda1 / rc^3,
    |phi2| by at most lambda2 |dv| / rc^3 <= lambda2 (v_max + v_body) / rc^3,
    |dH/drho| by at most (3 lambda1 + 5 lambda2 |dv|) / rc^4 and |dH/du| by lambda2 / rc^3,
and a particle's total error is at most that times the number of omitted bodies. For bodies
of uniform area density n, the omitted sum of phi1 is bounded by
    2 pi n lambda1 / rc       (integral of lambda1 d^-3 over the plane outside rc),
and the omitted |dphi1/drho| by 3 pi n lambda1 / rc^2; :func:`cutoff_for` inverts the
first to choose rc for a tolerance.
"""

from __future__ import annotations

import math

import numpy as np

from bridge.core import jit as aot
from bridge.core.jit import njit


def phi1_tail_bound(cutoff: float, lambda1: float, density: float) -> float:
    """Bound on the phi1 left out beyond ``cutoff`` for bodies of area ``density``."""
    return 2.0 * math.pi * density * lambda1 / cutoff


def cutoff_for(tolerance: float, lambda1: float, density: float) -> float:
    """Smallest cut-off whose phi1 tail bound (uniform ``density``) is ``tolerance``."""
    return 2.0 * math.pi * density * lambda1 / tolerance


def pair_bounds(cutoff: float, lambda1: float, lambda2: float, dv_max: float) -> dict:
    """Per omitted pair: the largest change of phi1, phi2 and of the loss gradients."""
    rc3, rc4 = cutoff**3, cutoff**4
    return {
        "phi1": lambda1 / rc3,
        "phi2": lambda2 * dv_max / rc3,
        "dH_drho": (3 * lambda1 + 5 * lambda2 * dv_max) / rc4,
        "dH_du": lambda2 / rc3,
    }


@njit(cache=True)
def build_csr(pos, n, radius):
    """For each of the first ``n`` points, every other point within ``radius``.

    A cell list of cell size ``radius`` (grown where the box would need too many cells).
    The points are counting-sorted by cell, x-major, so a particle's candidates (the 3 x 3
    cells around its own) are three contiguous runs of the sorted coordinates: no random
    reads per candidate.

    Args:
        pos: ``[m, 2]`` bodies (the n particles first).

    Returns:
        ``(offsets [n + 1], neighbours [nnz])`` int64, neighbours sorted per row.
    """
    m = pos.shape[0]
    lo_x, lo_y, hi_x, hi_y = pos[0, 0], pos[0, 1], pos[0, 0], pos[0, 1]
    for j in range(m):
        lo_x, hi_x = min(lo_x, pos[j, 0]), max(hi_x, pos[j, 0])
        lo_y, hi_y = min(lo_y, pos[j, 1]), max(hi_y, pos[j, 1])
    cell = radius
    while ((hi_x - lo_x) / cell + 1) * ((hi_y - lo_y) / cell + 1) > 4 * m + 64:
        cell *= 2.0
    nx = int((hi_x - lo_x) / cell) + 1
    ny = int((hi_y - lo_y) / cell) + 1
    key = np.empty(m, np.int64)
    start = np.zeros(nx * ny + 1, np.int64)  # start[c]: the first sorted place of cell c
    for j in range(m):
        c = int((pos[j, 0] - lo_x) / cell) * ny + int((pos[j, 1] - lo_y) / cell)
        key[j] = c
        start[c + 1] += 1
    for c in range(nx * ny):
        start[c + 1] += start[c]
    fill = start.copy()
    sx, sy, sj = np.empty(m), np.empty(m), np.empty(m, np.int64)
    for j in range(m):  # stable: ascending j within a cell
        k = fill[key[j]]
        fill[key[j]] = k + 1
        sx[k], sy[k], sj[k] = pos[j, 0], pos[j, 1], j
    r2 = radius * radius
    offsets = np.zeros(n + 1, np.int64)
    out = np.empty(0, np.int64)
    for sweep in range(2):  # count, then fill
        if sweep == 1:
            for i in range(n):
                offsets[i + 1] += offsets[i]
            out = np.empty(offsets[n], np.int64)
        for i in range(n):
            xi, yi = pos[i, 0], pos[i, 1]
            cx = int((xi - lo_x) / cell)
            cy = int((yi - lo_y) / cell)
            used = offsets[i]
            for gx in range(max(cx - 1, 0), min(cx + 2, nx)):
                for k in range(start[gx * ny + max(cy - 1, 0)], start[gx * ny + min(cy + 2, ny)]):
                    dx, dy = xi - sx[k], yi - sy[k]
                    if dx * dx + dy * dy < r2 and sj[k] != i:
                        if sweep == 1:
                            out[used] = sj[k]
                        used += 1
            if sweep == 0:
                offsets[i + 1] = used - offsets[i]
            elif used - offsets[i] <= 32:  # the usual row: insertion sort, no slice
                for a in range(offsets[i] + 1, used):
                    v, b = out[a], a - 1
                    while b >= offsets[i] and out[b] > v:
                        out[b + 1] = out[b]
                        b -= 1
                    out[b + 1] = v
            else:
                out[offsets[i] : used].sort()
    return offsets, out


def cell_lists(pos, n: int, radius: float):
    """:func:`build_csr` of any ``[m, 2]`` positions, through the install's build when
    there is one (:mod:`bridge.core.jit`: its types are made here)."""
    pos = np.ascontiguousarray(pos, dtype=np.float64).reshape(-1, 2)
    return aot.pick("build_csr", build_csr)(pos, int(n), float(radius))


class NeighbourList:
    """A Verlet list with a skin, rebuilt only when it could miss a pair.

    Args:
        cutoff: rc (model length units).
        skin: extra radius kept in the list.
        step_reach: how far the loss's estimates can move a pair closer in one step,
            eps (v_max + fastest body); updated from the bodies' speeds on each call.
    """

    def __init__(self, cutoff: float, skin: float, eps: float, v_max: float) -> None:
        self.cutoff, self.skin, self.eps, self.v_max = cutoff, skin, eps, v_max
        self._built_at: np.ndarray | None = None
        self._n = -1
        self._key = None
        self.rebuilds = 0

    def lists(self, body_pos: np.ndarray, body_vel: np.ndarray, n: int, key=None):
        """CSR lists for the first ``n`` bodies over all; rebuilt when needed.

        Args:
            key: identity of the bodies (e.g. their ids ``[m]``); a change forces a rebuild.
        """
        if key is not None and (self._key is None or not np.array_equal(key, self._key)):
            self._built_at, self._key = None, np.array(key, copy=True)
        reach = self.eps * (self.v_max + float(np.sqrt((body_vel**2).sum(1)).max(initial=0)))
        if (
            self._built_at is None
            or self._built_at.shape != body_pos.shape
            or self._n != n
            or 2.0 * float(np.sqrt(((body_pos - self._built_at) ** 2).sum(1)).max(initial=0))
            + reach
            >= self.skin
        ):
            self._offsets, self._nbrs = cell_lists(body_pos, n, self.cutoff + self.skin)
            self._built_at, self._n = body_pos.copy(), n
            self.rebuilds += 1
        return self._offsets, self._nbrs
