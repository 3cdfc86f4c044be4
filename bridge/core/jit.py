"""numba on first use, and the ahead-of-time build's exports when they fit.

bridge's njit functions are declared with :func:`njit`, which defers ``numba.njit`` to
their first call: numba costs ~0.25 s to import, and a default run with the build never
needs it. ``pip install`` runs setup.py, which builds the extension ``bridge._aot``
(:mod:`bridge.model.build`) from the same njit functions; :func:`pick` takes its export
where the arguments fit its one signature (pycc's wrappers check no types), else the JIT
twin. The build embeds a digest of what it was built from (:data:`SOURCES`, numba's
version, the target CPU); a build whose digest differs from the running one is not used.

Both compile for one fixed CPU, :func:`target`: on every x86-64 machine with AVX2 and FMA
(x86-64-v3) the code, and so every bit of every output, is the same, whatever the
machine's own CPU (an AVX-512 one included: host-tuned code would use its vector width,
FMA contraction and summation order, and the chaotic model amplifies one ulp).
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import logging
import os
import platform
import sys
import threading
from importlib.metadata import version
from pathlib import Path

import numpy as np

#: the files (under bridge/) whose code or constants the build compiles, this one
#: included (a test checks the list)
SOURCES = (
    "core/jit.py",
    "core/libm.py",
    "core/units.py",
    "model/build.py",
    "model/burst.py",
    "model/contacts.py",
    "model/equations.py",
    "model/kernels.py",
    "model/metrics.py",
    "model/neighbours.py",
    "model/network.py",
)

_F8 = np.dtype(np.float64)

#: the CPU the kernels are compiled for on any x86-64 machine that runs its code
PORTABLE_CPU = "x86-64-v3"
#: what x86-64-v3 adds to x86-64-v2, as llvmlite names the host's features
_V3_FEATURES = ("avx", "avx2", "bmi", "bmi2", "f16c", "fma", "lzcnt", "movbe", "xsave")


@functools.cache
def target() -> tuple[str, str]:
    """The CPU name and feature string numba compiles bridge's kernels for.

    :data:`PORTABLE_CPU` with its own features (none added) on an x86-64 host that has
    them all; else the host's own (an older x86-64 or another architecture: bits then
    hold on that CPU only, and the golden digests do not apply). The environment
    variable ``BRIDGE_CPU=host`` asks for the host's own anywhere: faster where the host
    has wider vectors (AVX-512: ``bridge bench`` measures it), its bits its own.

    Returns:
        ``(cpu_name, features)`` as numba's ``NUMBA_CPU_NAME``/``NUMBA_CPU_FEATURES`` take
        them.
    """
    import llvmlite.binding as llvm

    host = llvm.get_host_cpu_features()
    x86 = platform.machine().lower() in ("x86_64", "amd64")
    if os.environ.get("BRIDGE_CPU") != "host" and x86 and all(host.get(f) for f in _V3_FEATURES):
        return PORTABLE_CPU, ""
    return llvm.get_host_cpu_name(), host.flatten()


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
    A reference held outside bridge's modules (a test's ``from bridge.model.kernels import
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
    # numba reads its target from the environment when its compiler first runs
    os.environ["NUMBA_CPU_NAME"], os.environ["NUMBA_CPU_FEATURES"] = target()
    import numba
    from numba.extending import intrinsic as make_intrinsic

    numba.core.config.reload_config()  # (numba imported before: its config re-read)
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
        name: the export's name (a key of ``bridge.model.build._SMALL``, or ``contacts``).
        jit: the JIT-compiled twin, called instead.
        arrays, ndims: the array arguments to check, and their ranks.
    """
    built = compiled()
    if built is not None and fits(arrays, ndims):
        return getattr(built, name)
    return jit


def digest(root: Path | None = None) -> int:
    """What a build is valid for: the sources of :data:`SOURCES`, numba, the target CPU.

    Args:
        root: the folder holding :data:`SOURCES` (default: the ``bridge`` package's).

    Returns:
        a 60-bit integer (pycc exports numbers, not strings).
    """
    h = hashlib.sha256(version("numba").encode())  # (not numba.__version__: no import)
    for part in target():
        h.update(part.encode())
    root = Path(__file__).parents[1] if root is None else root
    for name in SOURCES:
        h.update((root / name).read_bytes())
    return int(h.hexdigest()[:15], 16)


@functools.cache
def compiled():
    """The installed build if it was made from what runs now, else None.

    Returns:
        the extension module, with ``step_serial(*flat arguments)`` (see
        :func:`bridge.model.kernels.step_outputs`) and ``contacts(...)``
        (:func:`bridge.model.contacts.overlapping_pairs`'s arguments, typed as
        ``bridge.model.build._CONTACTS``).
    """
    try:  # (by name: the extension is no module of the source tree)
        _aot = importlib.import_module("bridge._aot")
    except ImportError:
        return None
    return _aot if _aot.digest() == digest() else None
