"""The ahead-of-time build (bridge._aot) against the JIT-compiled kernels it is made of."""

import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy as np
import pytest
from conftest import imported_by_default_runs, random_input

from bridge.core import jit as aot
from bridge.core.config import ModelConfig
from bridge.model import contacts, metrics
from bridge.model.learner import step_arrays
from bridge.model.neighbours import NeighbourList

# what compares the build with the JIT needs one (where none was made, the install test
# says why: no C compiler is a skip, anything else a failure)
needs_build = pytest.mark.skipif(aot.compiled() is None, reason="no ahead-of-time build")
FIELDS = ("W", "b", "h", "v_next", "r_next", "heading_next", "inputs", "loss", "grad_norm")


def as_numpy(s):
    return s.map_arrays(lambda a: a.numpy())


@pytest.fixture
def jit_only(monkeypatch):
    """Runs the kernels as numba compiles them on first use, without the build."""

    def use():
        monkeypatch.setattr(aot, "compiled", lambda: None)

    return use


def test_the_install_built_the_kernels_from_these_sources():
    """`pip install -e .` (the README's) built bridge._aot; after an edit of a source the
    build is stale: install again. Without a C compiler there is no build (optional)."""
    if aot.compiled() is None:
        try:
            import bridge._aot  # noqa: F401
        except ImportError:
            cc = (sysconfig.get_config_var("CC") or "cc").split()[0]
            if shutil.which(cc) is None:
                pytest.skip(f"no C compiler ({cc}): the kernels compile on first use")
            pytest.fail("no ahead-of-time build: pip install -e .")
        pytest.fail(
            "the ahead-of-time build is stale (other sources, numba or CPU): pip install -e ."
        )


@needs_build
def test_a_default_run_never_imports_numba(tmp_path):
    """numba costs ~0.25 s to import: with the build, a default run, standalone or in
    SUMO, calls only the build's exports, and bridge's njit functions wait for a first
    call (aot.njit)."""
    assert imported_by_default_runs(tmp_path, ["numba"]) == [False]


def test_the_deferred_njit_functions_become_numba_dispatchers():
    """On first use every aot.njit function of bridge is replaced, in its module, by its
    dispatcher (numba resolves callees among a module's globals), an aot.intrinsic by
    numba's intrinsic, and the threaded step's prange by numba's: with the builtin range
    it would run serially, silently."""
    import numba
    from numba.core.extending import _Intrinsic
    from numba.core.registry import CPUDispatcher

    from bridge.core import units
    from bridge.model import equations as E
    from bridge.model import kernels, neighbours

    aot.load()
    assert kernels.prange is numba.prange
    for f in (
        kernels.step_serial,
        kernels._blocks,
        E.pair,
        contacts.overlapping_pairs,
        contacts.tally_pairs,
        neighbours.build_csr,
        units._model_to_sumo,
    ):
        assert isinstance(f, CPUDispatcher), f
    assert isinstance(kernels._row_dot, _Intrinsic)  # aot.intrinsic
    assert kernels._blocks.targetoptions["parallel"] is True


CASES = {
    "elman": {},
    "sync, zeroth order": {"recurrence": "sync", "order": 0},
    "settle-3": {"recurrence": "settle-3"},
    "stabilised": {"inputs": "log1p", "grad_clip": 1.0, "lambda1": 2e7, "lambda2": 5e7},
    "other scalars": {"lambda1": 3e6, "lambda2": 2e5, "eta": 0.3, "eps": 0.7, "v_max": 1.3},
    "study options": {"speed_floor": 0.2, "extent": 150.0},
    "cut-off": {"cutoff": 400.0},
}


@needs_build
@pytest.mark.parametrize("case", list(CASES))
def test_the_built_step_is_the_jit_step_bit_for_bit(case, jit_only, monkeypatch):
    s = as_numpy(random_input(n=40, k=5, seed=len(case), spread=1500))
    cfg = ModelConfig(**CASES[case])
    calls = []
    built = aot.compiled()
    spy = type(
        "Spy",
        (),
        {
            "step_serial": lambda self, *a: calls.append(built.step_serial(*a)),
            "__getattr__": lambda self, name: getattr(built, name),  # the other exports
        },
    )
    monkeypatch.setattr(aot, "compiled", lambda: spy())
    nl = NeighbourList(cfg.cutoff, 50.0, cfg.eps, cfg.v_max) if cfg.cutoff else None
    fast = step_arrays(s, cfg, neighbours=nl)
    assert len(calls) == 1  # the build ran it
    jit_only()
    nl = NeighbourList(cfg.cutoff, 50.0, cfg.eps, cfg.v_max) if cfg.cutoff else None
    slow = step_arrays(s, cfg, neighbours=nl)
    for f in FIELDS:
        assert np.array_equal(getattr(fast, f), getattr(slow, f)), f


@needs_build
@pytest.mark.parametrize("cfg", [ModelConfig(dtype="float32"), ModelConfig(grad_steps=2)])
def test_what_the_build_has_no_signature_for_runs_compiled_on_first_use(cfg, monkeypatch):
    built = aot.compiled()
    spy = type("Spy", (), {"step_serial": lambda self, *a: pytest.fail("called the build")})
    monkeypatch.setattr(aot, "compiled", lambda: spy())
    s = as_numpy(random_input(n=8, k=2, seed=3))
    if cfg.dtype == "float32":
        s = s.map_arrays(lambda a: a.astype(np.float32))
    step_arrays(s, cfg)
    assert built is not None


def test_the_built_contacts_are_the_jit_contacts_for_any_input_types(jit_only):
    """float32, lists, strided views and a strided learner mask reach the build converted
    (its wrapper checks no types: a wrong one would crash)."""
    rng = np.random.default_rng(5)
    calls = []
    for p in (30, 300):  # all pairs, and the cell list
        c = rng.uniform(0, 12 * np.sqrt(p), (p, 2))
        ang = rng.uniform(0, 2 * np.pi, p)
        h = np.stack([np.cos(ang), np.sin(ang)], 1)
        lengths, widths = rng.uniform(3, 6, p), rng.uniform(1.5, 2.5, p)
        learner = np.repeat(rng.random(p) < 0.7, 2)[::2]
        calls += [
            (c, h, lengths, widths, learner, False),
            (
                c.astype(np.float32),
                h.tolist(),
                lengths.astype(np.float32),
                list(widths),
                learner,
                True,
            ),
            (np.asfortranarray(c), h[::1], lengths, widths, None, False),
        ]
    built = [contacts.contacts(*a) for a in calls]
    assert len(built[0][0]) > 3 and len(built[3][0]) > 3
    jit_only()
    for a, got in zip(calls, built, strict=True):
        want = contacts.contacts(*a)
        assert np.array_equal(got[0], want[0]) and got[1:] == want[1:]


@needs_build
def test_a_build_from_other_sources_is_not_used(tmp_path, monkeypatch):
    here = __import__("bridge").__path__[0]
    for name in aot.SOURCES:
        (tmp_path / name).parent.mkdir(exist_ok=True)
        shutil.copy(f"{here}/{name}", tmp_path / name)
    assert aot.digest(tmp_path) == aot.digest()
    src = tmp_path / "model" / "kernels.py"
    src.write_text(src.read_text().replace("BLOCK = 64", "BLOCK = 32"))
    edited = aot.digest(tmp_path)
    assert edited != aot.digest()
    monkeypatch.setattr(aot, "digest", lambda: edited)
    aot.compiled.cache_clear()
    try:
        assert aot.compiled() is None
    finally:
        monkeypatch.undo()
        aot.compiled.cache_clear()
    assert aot.compiled() is not None


def test_sources_name_every_module_the_build_compiles():
    """What setup.py imports to build, with bridge's package __init__ skipped as there."""
    probe = (
        "import sys, types; pkg = types.ModuleType('bridge'); "
        f"pkg.__path__ = [{__import__('bridge').__path__[0]!r}]; sys.modules['bridge'] = pkg; "
        "from bridge.model import build; "
        "print(' '.join(sorted(m.__file__ for m in sys.modules.values() "
        "if m.__name__.startswith('bridge.') and not m.__file__.endswith('__init__.py'))))"
    )
    p = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, check=True
    )
    here = Path(__import__("bridge").__path__[0])
    assert {str(Path(f).relative_to(here)) for f in p.stdout.split()} == set(aot.SOURCES)


@needs_build
def test_the_built_loop_kernels_are_the_jit_ones():
    """The loop's small kernels, built and JIT-compiled, on the same inputs (one with a
    NaN planted where all_finite must find it)."""
    from bridge.model import kernels

    built = aot.compiled()
    rng = np.random.default_rng(7)
    n = 40
    fields = [rng.normal(size=s) for s in ((n, 4), (n,), (n, 26), (n, 24), (n, 2), (n, 2))]
    assert built.all_finite(*fields) is kernels.all_finite(*fields) is True
    for k in range(6):
        bad = [f.copy() for f in fields]
        bad[k].flat[min(k * 7, bad[k].size - 1)] = np.nan if k % 2 else np.inf
        assert built.all_finite(*bad) is kernels.all_finite(*bad) is False, k
    r, dest = rng.uniform(0, 100, (n, 2)), rng.uniform(0, 100, (n, 2))
    dest.flags.writeable = False  # as the loop passes it
    got, want = np.ones(n, bool), np.zeros(n, bool)
    assert built.arrived(r, dest, 30.0, got) == metrics.arrived_into(r, dest, 30.0, want) > 0
    assert np.array_equal(got, want)
    loss = rng.normal(size=(n, 4)) * 1e6
    got, want = np.full(4, np.nan), np.full(4, np.inf)
    built.column_means(loss, got)
    metrics.column_means_into(loss, want)
    assert np.array_equal(got, want)
    lengths, widths = rng.uniform(3, 6, n), rng.uniform(1, 3, n)
    assert built.max_diagonal(lengths, widths) == contacts._max_diagonal(lengths, widths)
    pairs = contacts._sorted_pairs(rng.integers(0, n, (60, 2)))
    before = contacts._sorted_pairs(np.concatenate([pairs[::3], rng.integers(0, n, (9, 2))]))
    learner = rng.random(n) < 0.6
    assert built.tally(pairs, before, learner) == contacts.tally_pairs(pairs, before, learner)
    person = rng.random(n) < 0.5
    assert built.tally_persons(pairs, before, learner, person) == contacts.tally_persons(
        pairs, before, learner, person
    )
    from bridge.core import units

    r, v, h = rng.normal(size=(n, 2)) * 1e3, rng.normal(size=(n, 2)), rng.normal(size=(n, 2))
    h[0], h[1] = (0.0, -1.0), np.nan
    sumo = [[np.empty((n, 2)), np.empty(n), np.empty(n)] for _ in range(2)]
    built.model_to_sumo(r, v, h, lengths, 0.02, 0.2, *sumo[0])
    units._model_to_sumo(r, v, h, lengths, 0.02, 0.2, *sumo[1])
    model = [[np.empty((n, 2)) for _ in range(3)] + [np.empty(n), np.empty(n)] for _ in range(2)]
    built.sumo_to_model(*sumo[0], lengths, widths, 0.02, 0.2, *model[0])
    units._sumo_to_model(*sumo[0], lengths, widths, 0.02, 0.2, *model[1])
    for a, b in zip(sumo[0] + model[0], sumo[1] + model[1], strict=True):
        np.testing.assert_array_equal(a, b)


def test_fits_accepts_only_the_built_types():
    a = np.zeros((4, 2))
    assert aot.fits((a, a[:, 0].copy()), (2, 1))
    for bad in (a.astype(np.float32), a[::2], a.T, a.tolist(), a.reshape(-1)):
        assert not aot.fits((bad,), (2,))


@pytest.mark.parametrize("model", [ModelConfig(dtype="float32"), ModelConfig(kernel="torch")])
def test_runs_the_build_has_no_signature_for_take_the_jit_path_at_every_call(model):
    """float32 arrays (and the torch kernel's) reach the loop's call sites: each checks
    before it calls the build (a wrong type would crash the process)."""
    from bridge import RunConfig, WorldConfig, kinematic_world

    sim = kinematic_world(RunConfig(model=model, world=WorldConfig(n=12, size=1500), seed=2))
    sim.run(30)
    assert sim.metrics.steps == 30


def test_the_public_metrics_take_any_float_arrays(jit_only):
    rng = np.random.default_rng(1)
    r, dest = rng.uniform(0, 100, (30, 2)), rng.uniform(0, 100, (30, 2))
    loss = rng.normal(size=(30, 4))
    calls = [(r.astype(np.float32), dest), (r[:, ::-1], dest), (r, dest.T.copy().T)]
    got = [metrics.arrived(a, b, 40.0) for a, b in calls]
    m = metrics.RunMetrics()
    m.record_step(np.arange(30), loss.astype(np.float32), got[0][0], None)
    m.record_step(np.arange(30), loss[:, ::-1], got[0][0], None)
    jit_only()
    for (a, b), g in zip(calls, got, strict=True):
        want = metrics.arrived(a, b, 40.0)
        assert np.array_equal(g[0], want[0]) and g[1] == want[1]
    w = metrics.RunMetrics()
    w.record_step(np.arange(30), loss.astype(np.float32), got[0][0], None)
    w.record_step(np.arange(30), loss[:, ::-1], got[0][0], None)
    assert m.last == w.last and m.summary() == w.summary()


@needs_build
def test_the_built_cell_lists_are_the_jit_ones_for_any_input_types(jit_only, monkeypatch):
    from bridge.model.neighbours import cell_lists

    rng = np.random.default_rng(3)
    pos = rng.uniform(0, 3000, (400, 2))
    calls = [(pos, 300, 250.0), (pos.astype(np.float32), 400, 90), (pos.T.copy().T, 7, 1e4)]
    built, used = aot.compiled(), []
    spy = type("Spy", (), {"build_csr": lambda self, *a: used.append(1) or built.build_csr(*a)})
    monkeypatch.setattr(aot, "compiled", lambda: spy())
    got = [cell_lists(*a) for a in calls]
    assert len(got[0][1]) > 400 and len(used) == 3
    jit_only()
    for a, g in zip(calls, got, strict=True):
        want = cell_lists(*a)
        assert np.array_equal(g[0], want[0]) and np.array_equal(g[1], want[1])
