"""bridge.core.libm: libm's functions elementwise, the same bits on every CPU; and no numpy
transcendental ufunc anywhere else in bridge (their code follows the CPU)."""

import math
import re
from pathlib import Path

import numpy as np
import pytest

from bridge.core import libm

BRIDGE = Path(__file__).resolve().parents[1] / "bridge"


def _values(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = rng.normal(0.0, 30.0, n)
    x[:6] = [0.0, -0.0, np.inf, -np.inf, np.nan, 1e-300]
    return x


@pytest.mark.parametrize("n", [8, 1000])  # the Python path and the compiled one
def test_each_function_is_libm_s_bit_for_bit(n):
    x, y = _values(n, 1), _values(n, 2)
    np.testing.assert_array_equal(
        libm.atan2(y, x), [math.atan2(a, b) for a, b in zip(y, x, strict=True)]
    )
    small = np.clip(x, -700.0, 700.0)
    np.testing.assert_array_equal(libm.exp(small), [math.exp(a) for a in small])
    finite = x[np.isfinite(x)]
    s, c = libm.sin_cos(finite)
    np.testing.assert_array_equal(s, [math.sin(a) for a in finite])
    np.testing.assert_array_equal(c, [math.cos(a) for a in finite])
    np.testing.assert_array_equal(libm.unit(finite)[:, 0], c)
    u = np.tanh(finite)  # in [-1, 1]
    np.testing.assert_array_equal(libm.acos(u), [math.acos(a) for a in u])


def test_shapes_broadcast_and_come_back():
    y = np.arange(24.0).reshape(2, 3, 4)
    got = libm.atan2(y, 2.0)
    assert got.shape == (2, 3, 4)
    assert got[1, 2, 3] == math.atan2(23.0, 2.0)
    assert libm.unit(np.zeros((5, 2))).shape == (5, 2, 2)


_UFUNC = re.compile(
    r"\bnp\.(sin|cos|tan|arcsin|arccos|arctan|arctan2|sinh|cosh|tanh|arcsinh|arccosh|"
    r"arctanh|exp|exp2|expm1|log|log2|log10|log1p|power|cbrt|logaddexp)\("
)
_ALLOWED: set[str] = set()  # (none: the torch reference computes in torch)


def test_no_numpy_transcendental_ufunc_in_bridge():
    """Every transcendental function bridge computes goes through bridge.core.libm."""
    found = []
    for path in sorted(BRIDGE.rglob("*.py")):
        rel = path.relative_to(BRIDGE).as_posix()
        if rel in _ALLOWED:
            continue
        for k, line in enumerate(path.read_text().splitlines(), 1):
            if _UFUNC.search(line.split("#")[0]):
                found.append(f"{rel}:{k}: {line.strip()}")
    assert not found, "numpy transcendental ufuncs (use bridge.core.libm):\n" + "\n".join(found)


def test_the_check_sees_a_call():
    assert _UFUNC.search("    y = np.exp(-t / tau)")
    assert not _UFUNC.search("    y = libm.exp(-t / tau)")
