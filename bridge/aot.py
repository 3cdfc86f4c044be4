"""Ahead-of-time build of the kernels a default run calls (numba.pycc), made at install.

numba compiles a kernel on its first call and then caches it on disk. On a fresh install,
that first call was most of the first run: the main job took 21 s longer cold than warm,
18 s of it the serial learning step; a warm run still spent 0.6 s loading numba's cache.
``pip install`` runs setup.py, which builds the extension ``bridge._aot`` with
:func:`build` for the install machine's CPU. Its exports are the same njit functions
(:func:`bridge.kernels.step_serial`, :func:`bridge.metrics._contacts`, the loop's small
kernels and the cell lists in ``_SMALL``), so nothing is written twice, and a default run
(float64, one gradient step, the serial step) compiles nothing. Anything else (float32,
the torch kernel, the threaded step, ``--grad-steps`` > 1, an install without a C
compiler) compiles on first use as before.

Against the JIT-compiled kernels the build is bit-identical on this machine (tested).
pycc's wrappers do not check argument types: a float32 array passed for a float64 one
crashed the process, as measured. So each export has one signature, and its caller in
bridge guarantees it, by construction or with :func:`fits` (:func:`pick` chooses).

The build embeds a digest of what it was built from: the sources of :data:`SOURCES`,
numba's version and the CPU. A build whose digest differs from the running one is not
used, e.g. an editable install whose kernels were edited since (install again), or
another CPU sharing the install.

bridge's njit functions are declared with :func:`njit` (here), which defers
``numba.njit`` to their first call: numba costs ~0.25 s to import, and a default run with
the build never needs it.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import sys
import threading
from pathlib import Path

import numpy as np

#: bridge's modules whose code or constants the build compiles, this one included (a test
#: checks the list).
SOURCES = ("aot", "kernels", "metrics", "neighbours", "network", "units")

_F, _I = "f8", "i8"
_A1, _A2, _A3 = "f8[::1]", "f8[:, ::1]", "f8[:, :, ::1]"
# the step's flat arguments, in the order of kernels' structures: Net, Learners, br, bv,
# NeighbourCSR, Model (its 18 scalars), Outputs (W, b, h, then six [n, k] and grad_norm)
_MODEL = (_F,) * 8 + (_I, _I, "b1", _F, "b1", _F, _F, _F, _F, _I)
_OUTPUTS = (_A3, _A2, _A2) + (_A2,) * 5 + (_A1,)
_STEP = (_A3, _A2, _A2) + (_A2,) * 4 + (_A2, _A2) + ("i8[::1]", "i8[::1]") + _MODEL + _OUTPUTS
_CONTACTS = "Tuple((i8[:, ::1], f8))(f8[:, ::1], f8[:, ::1], f8[::1], f8[::1], b1[::1], " \
            "i8[::1], i8[::1], f8, b1, b1)"  # fmt: skip
# the loop's other kernels, all @njit with default flags: (module, function, signature)
_SMALL = {
    "all_finite": ("kernels", "all_finite", f"b1({_A2}, {_A1}, {_A2}, {_A2}, {_A2}, {_A2})"),
    "arrived": ("metrics", "_arrived", f"i8({_A2}, {_A2}, f8, b1[::1])"),
    "column_means": ("metrics", "_column_means", f"void({_A2}, {_A1})"),
    "max_diagonal": ("metrics", "_max_diagonal", f"f8({_A1}, {_A1})"),
    "tally": ("metrics", "_tally", "UniTuple(i8, 4)(i8[:, ::1], i8[:, ::1], b1[::1])"),
    "build_csr": ("neighbours", "build_csr", f"Tuple((i8[::1], i8[::1]))({_A2}, i8, f8)"),
    "model_to_sumo": (
        "units",
        "_model_to_sumo",
        f"void({_A2}, {_A2}, {_A2}, {_A1}, f8, f8, {_A2}, {_A1}, {_A1})",
    ),
    "sumo_to_model": (
        "units",
        "_sumo_to_model",
        f"void({_A2}, {_A1}, {_A1}, {_A1}, {_A1}, f8, f8, {_A2}, {_A2}, {_A2}, {_A1}, {_A1})",
    ),
}
_F8 = np.dtype(np.float64)


# -- njit on first use -----------------------------------------------------------------

#: numba.prange in njit code: the builtin range until numba is loaded, then swapped in
#: (:func:`load`), as numba recognises its own prange only
prange = range
_DEFERRED: list[Jit] = []  # every Jit made, in the order of their definitions
_LOADING = threading.Lock()  # one load at a time (two threads' first calls)


class Jit:
    """``numba.njit(**options)(py_func)``, made on first use (``options`` None:
    ``numba.extending.intrinsic(py_func)``, see :func:`intrinsic`).

    Calling it, or reading an attribute numba's dispatcher has (``signatures``,
    ``_cache``, ...), runs :func:`load`, which makes every Jit's dispatcher and puts them
    in place of the Jits in bridge's modules: numba resolves an njit function's callees
    among its module's globals when it compiles, so they must be dispatchers by then.
    A reference held outside bridge's modules (a test's ``from bridge.kernels import
    step_serial``) stays a Jit and forwards to its dispatcher.
    """

    def __init__(self, py_func, options: dict) -> None:
        self.py_func, self.options, self.dispatcher = py_func, options, None
        functools.update_wrapper(self, py_func)
        _DEFERRED.append(self)

    def __call__(self, *args, **kwargs):
        return (self.dispatcher or load(self))(*args, **kwargs)

    def __getattr__(self, name: str):
        if name.startswith("__") or name in ("py_func", "options", "dispatcher"):
            raise AttributeError(name)  # (copy and pickle probe before __init__ ran)
        return getattr(self.dispatcher or load(self), name)


def njit(**options):
    """The decorator ``numba.njit(**options)``, deferred to first use (:class:`Jit`)."""
    return lambda py_func: Jit(py_func, options)


def intrinsic(typer) -> Jit:
    """The decorator ``numba.extending.intrinsic``, deferred as :func:`njit` is: an
    intrinsic is callable from njit code only, so it is made when they are."""
    return Jit(typer, None)


def load(jit: Jit | None = None):
    """Import numba, make the dispatcher of every :class:`Jit` that has none, and put
    each in place of its Jit (and numba's ``prange`` in place of :data:`prange`) in every
    loaded bridge module. Idempotent.

    Returns:
        ``jit``'s dispatcher (None without ``jit``).
    """
    import numba
    from numba.extending import intrinsic as make_intrinsic

    with _LOADING:
        for j in _DEFERRED:
            if j.dispatcher is None:
                make = make_intrinsic if j.options is None else numba.njit(**j.options)
                j.dispatcher = make(j.py_func)
        for name, module in list(sys.modules.items()):
            space = getattr(module, "__dict__", None)  # (None: an import blocked, as tests do)
            if space is None or not (name == "bridge" or name.startswith("bridge.")):
                continue
            for key, value in list(space.items()):
                if type(value) is Jit:
                    space[key] = value.dispatcher
                elif key == "prange" and value is range and module is not sys.modules[__name__]:
                    space[key] = numba.prange
    return None if jit is None else jit.dispatcher


#: bridge's logger; the CLI shows its INFO lines on stderr (none with ``--quiet``)
LOG = logging.getLogger("bridge")
#: what a run says while numba compiles (silently, for seconds: ~30 s for the threaded step)
COMPILING = "compiling kernels, first run only ..."
_announced = threading.Event()  # COMPILING said in this process (numba compiles per process)


def compiles(dispatcher) -> bool:
    """Whether calling numba's ``dispatcher`` now compiles it: it has no signature in this
    process and none in numba's disk cache. Reads the cache index through numba's internal
    ``_cache`` attribute; if that ever changes, it says False rather than fail."""
    try:
        return not dispatcher.signatures and not dispatcher._cache._cache_file._load_index()
    except Exception:
        return False


def announce(dispatchers=()) -> None:
    """Log :data:`COMPILING` (INFO), once per process, if calling any of ``dispatchers``
    compiles (:func:`compiles`); with none given, unconditionally."""
    if not _announced.is_set() and (not dispatchers or any(map(compiles, dispatchers))):
        _announced.set()
        LOG.info(COMPILING)


def fits(arrays, ndims) -> bool:
    """Whether ``arrays`` are C-contiguous float64 ndarrays of these ranks, as an export
    taking them was built (its wrapper checks nothing).

    Args:
        arrays: the arrays; ndims: their ranks, in the same order.
    """
    if len(arrays) != len(ndims):  # (not zip's strict=True: its keyword costs 0.5 us a call)
        raise ValueError(f"{len(arrays)} arrays for {len(ndims)} ranks")
    for a, nd in zip(arrays, ndims):  # noqa: B905 - lengths checked above
        if type(a) is not np.ndarray or a.dtype != _F8 or a.ndim != nd or not a.flags.c_contiguous:
            return False
    return True


def pick(name: str, jit, arrays=(), ndims=()):
    """The export ``name`` of the current build if there is one and ``arrays`` fit it
    (:func:`fits`; none given: the caller typed every argument by construction), else
    ``jit``, the njit function it was built from.

    Args:
        name: the export's name (a key of ``_SMALL``, or ``contacts``).
        jit: the JIT-compiled twin, called instead.
        arrays, ndims: the array arguments to check, and their ranks.
    """
    built = compiled()
    if built is not None and fits(arrays, ndims):
        return getattr(built, name)
    return jit


def digest(root: Path | None = None) -> int:
    """What a build is valid for: the sources of :data:`SOURCES`, numba, the host CPU.

    Args:
        root: the folder of the sources (default: this package's).

    Returns:
        a 60-bit integer (pycc exports numbers, not strings).
    """
    from importlib.metadata import version

    import llvmlite.binding as llvm

    h = hashlib.sha256(version("numba").encode())  # (not numba.__version__: no import)
    h.update(llvm.get_host_cpu_name().encode())
    h.update(llvm.get_host_cpu_features().flatten().encode())
    root = Path(__file__).parent if root is None else root
    for name in SOURCES:
        h.update((root / f"{name}.py").read_bytes())
    return int(h.hexdigest()[:15], 16)


def build(target: Path) -> Path:
    """Compile the exports into the extension module file ``target`` (setup.py's step).

    Args:
        target: the extension's path, e.g. ``bridge/_aot.cpython-311-x86_64-linux-gnu.so``.

    Returns:
        ``target``.
    """
    from numba.pycc import CC

    from bridge import kernels, metrics, neighbours, units

    load()  # pycc compiles the njit functions' Python code: their callees must be dispatchers
    stamp = digest()
    cc = CC(target.name.split(".")[0])
    cc.output_dir, cc.output_file = str(target.parent), target.name
    cc.target_cpu = "host"  # what the JIT compiles for, so the bits agree
    cc.verbose = False

    @cc.export("digest", "i8()")
    def _digest():
        return stamp

    @cc.export("step_serial", f"void({', '.join(_STEP)})")
    def _step(W, b, h, r, v, hd, dest, br, bv, off, idx, lam1, lam2, eta, eps, v_max, floor,
              floor2, shift, mode, K, log_inputs, clip, use_list, cutoff2, speed_floor, speed_k,
              extent, grad_steps, oW, ob, oh, vn, rn, hn, inp, loss, gn):  # fmt: skip
        kernels.step_serial(
            (W, b, h), (r, v, hd, dest), br, bv, (off, idx),
            (lam1, lam2, eta, eps, v_max, floor, floor2, shift, mode, K, log_inputs, clip,
             use_list, cutoff2, speed_floor, speed_k, extent, grad_steps),
            (oW, ob, oh, vn, rn, hn, inp, loss, gn),
        )  # fmt: skip

    @cc.export("contacts", _CONTACTS)
    def _contacts(centres, headings, lengths, widths, learner, offsets, neighbours, reach, every,
                  with_learner):  # fmt: skip
        return metrics._contacts(centres, headings, lengths, widths, learner, offsets,
                                 neighbours, reach, every, with_learner)  # fmt: skip

    modules = {"kernels": kernels, "metrics": metrics, "neighbours": neighbours, "units": units}
    for name, (module, function, sig) in _SMALL.items():
        # (njit's default flags, as pycc's: the export compiles the same function)
        cc.export(name, sig)(getattr(modules[module], function).py_func)
    target.parent.mkdir(parents=True, exist_ok=True)
    cc.compile()
    return target


@functools.cache
def compiled():
    """The installed build if it was made from what runs now, else None.

    Returns:
        the extension module, with ``step_serial(*flat arguments)`` (see
        :func:`bridge.kernels.step_outputs`) and ``contacts(...)``
        (:func:`bridge.metrics._contacts`'s arguments, typed as ``_CONTACTS``).
    """
    try:
        from bridge import _aot
    except ImportError:
        return None
    return _aot if _aot.digest() == digest() else None
