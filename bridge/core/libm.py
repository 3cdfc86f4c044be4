"""Elementary functions whose bits do not depend on the CPU: the C library's, elementwise.

numpy's transcendental ufuncs (``np.arctan2``, ``np.exp``, ``np.sin`` ...) choose their
code when numpy loads, by the CPU: on an AVX-512 machine ``np.arctan2`` and ``np.exp`` run
vectorised approximations that differ from an AVX2 machine's by an ulp here and there, and
the chaotic model and its fits amplify one ulp. These functions call libm's scalar
functions instead (glibc picks one variant for every CPU with FMA, which x86-64-v3 has):
from compiled loops for arrays (numba, for :func:`bridge.core.jit.target`; exported by the
ahead-of-time build, so a default run compiles nothing), from :mod:`math` for a few values.
Both are the same libm calls, so they agree bit for bit (tested). bridge calls no numpy
transcendental ufunc outside the torch reference (tested).

Each takes and returns float64 arrays of any shape (``y``/``x`` broadcast together).
"""

from __future__ import annotations

import math

import numpy as np

from bridge.core import jit as aot
from bridge.core.jit import njit

#: below this many values a Python loop over :mod:`math` beats the compiled call
_FEW = 16


@njit(cache=True)
def _atan2(y, x, out):
    for i in range(out.shape[0]):
        out[i] = math.atan2(y[i], x[i])


@njit(cache=True)
def _exp(x, out):
    for i in range(out.shape[0]):
        out[i] = math.exp(x[i])


@njit(cache=True)
def _sin_cos(x, sin, cos):
    for i in range(x.shape[0]):
        sin[i], cos[i] = math.sin(x[i]), math.cos(x[i])


def _flat(*arrays) -> tuple[tuple[int, ...], list[np.ndarray]]:
    parts = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in arrays))
    return parts[0].shape, [np.ascontiguousarray(p).reshape(-1) for p in parts]


def atan2(y, x) -> np.ndarray:
    """libm's ``atan2(y, x)`` elementwise, in radians."""
    shape, (fy, fx) = _flat(y, x)
    if fy.size < _FEW:
        return np.array(list(map(math.atan2, fy.tolist(), fx.tolist())), np.float64).reshape(shape)
    out = np.empty(fy.size)
    aot.pick("atan2", _atan2)(fy, fx, out)
    return out.reshape(shape)


def exp(x) -> np.ndarray:
    """libm's ``exp(x)`` elementwise."""
    shape, (fx,) = _flat(x)
    if fx.size < _FEW:
        return np.array(list(map(math.exp, fx.tolist())), np.float64).reshape(shape)
    out = np.empty(fx.size)
    aot.pick("exp", _exp)(fx, out)
    return out.reshape(shape)


def sin_cos(x) -> tuple[np.ndarray, np.ndarray]:
    """libm's ``sin(x)`` and ``cos(x)`` elementwise (``x`` in radians)."""
    shape, (fx,) = _flat(x)
    if fx.size < _FEW:
        values = fx.tolist()
        s = np.array(list(map(math.sin, values)), np.float64)
        c = np.array(list(map(math.cos, values)), np.float64)
    else:
        s, c = np.empty(fx.size), np.empty(fx.size)
        aot.pick("sin_cos", _sin_cos)(fx, s, c)
    return s.reshape(shape), c.reshape(shape)


def acos(x) -> np.ndarray:
    """libm's ``acos(x)`` elementwise, in radians (a few values: :mod:`math` only)."""
    shape, (fx,) = _flat(x)
    return np.array(list(map(math.acos, fx.tolist())), np.float64).reshape(shape)


def unit(angle) -> np.ndarray:
    """``[cos a, sin a]`` stacked on a last axis: ``[..., 2]`` (``angle`` in radians)."""
    s, c = sin_cos(angle)
    return np.stack((c, s), -1)
