"""The fast lane (bridge.sim.lane, bridge.model.burst): Coupling.run in bursts of compiled
steps gives the bits of Coupling.step taken one by one, every way a burst ends included."""

import collections
import json
import math

import numpy as np
import pytest

from bridge.cli import main
from bridge.core.config import ModelConfig, OutputConfig, RunConfig, WorldConfig
from bridge.core.errors import ModelDiverged
from bridge.experiments import bench_city
from bridge.model import burst, contacts, kernels
from bridge.sim import coupling as coupling_module
from bridge.sim import lane
from bridge.sim.backend import Bodies, KinematicBackend
from bridge.sim.coupling import Coupling
from bridge.sim.standalone import kinematic_world
from bridge.sim.substeps import SubstepBackend


def world(n, size, seed=0, mode="stop", **model):
    cfg = RunConfig(
        model=ModelConfig(**model),
        world=WorldConfig(n=n, size=size),
        seed=seed,
        output=OutputConfig(on_diverge=mode),
    )
    return kinematic_world(cfg)


def state(sim) -> tuple:
    """Everything a run carries, as comparable values (arrays as bytes)."""
    pop, lr = sim.population, sim.backend.read().learners
    arrays = (pop.W, pop.b, pop.h, pop.dest, pop.dest_step, lr.r, lr.v, lr.heading)
    return (
        sim.step_index,
        sim.backend.frame,
        [a.tobytes() for a in arrays],
        repr(sim.metrics.state()),
        repr(sim.summary()),
        repr(sim.rng_world.bit_generator.state),
        repr(sim.rng_net.bit_generator.state),
    )


@pytest.fixture
def ends(monkeypatch):
    """How each burst of the lane ended (a STOPS name), and None for a closed lane."""
    seen = collections.Counter()
    run = lane.run

    def spy(c, limit):
        got = run(c, limit)
        seen[None if got is None else burst.STOPS[got[1]]] += 1
        return got

    monkeypatch.setattr(coupling_module.lane, "run", spy)
    return seen


# (n, side, steps, seed): the paper's density (arrivals end bursts); a crowded square
# whose spawn overlaps outlast the first step (the tally carries them); four cars far
# apart, coming closer (527 -> 468, never within the contacts' reach of 295: the burst
# looks further, by all pairs); more cars than that, far apart (every step looks
# further with a k-d tree, in Python)
WORLDS = {
    "paper": (50, 5000.0, 700, 0),
    "crowded": (25, 1500.0, 300, 0),
    "far": (4, 3000.0, 200, 2),
    "far, many": (contacts.BRUTE + 1, 90000.0, 3, 0),
}


@pytest.mark.parametrize("name", WORLDS)
def test_bursts_give_the_bits_of_single_steps(name, ends):
    n, size, steps, seed = WORLDS[name]
    one, bursts = world(n, size, seed), world(n, size, seed)
    for _ in range(steps):
        one.step()
    ends.clear()
    bursts.run(steps)
    assert state(bursts) == state(one)
    expected = {"paper": "arrival", "crowded": "arrival", "far": "steps"}.get(name, "far")
    assert ends[expected] > 0
    assert (ends["far"] > 0) == (name == "far, many")
    assert one.metrics.collisions.min_distance < math.inf
    if name == "crowded":  # the spawn pairs were carried through a burst
        c = bursts.metrics.collisions
        assert c.spawn_pair_steps > c.spawn_events > 0
    else:
        assert name != "paper" or ends["steps"] > 0


def test_the_threaded_and_the_jit_steps_give_the_same_bits(monkeypatch):
    """Beyond the serial kernel's size the burst runs the threaded step, JIT-compiled;
    without the install's build the serial one JIT-compiled too."""
    n = int(math.isqrt(kernels.PARALLEL_PAIRS)) + 1
    one, bursts = world(n, 7000.0), world(n, 7000.0)
    for _ in range(6):
        one.step()
    bursts.run(6)
    assert state(bursts) == state(one)
    monkeypatch.setattr(kernels, "has_built_step", lambda cfg: False)
    jit = world(20, 2000.0)
    jit.run(40)
    built = world(20, 2000.0)
    monkeypatch.undo()
    built.run(40)
    assert state(jit) == state(built)


def test_a_population_handed_out_is_never_written():
    sim = world(20, 2000.0)
    sim.run(3)
    held = sim.population
    before = [a.copy() for a in (held.W, held.b, held.h)]
    sim.run(11)  # an odd and an even count of steps after it
    sim.run(10)
    assert all(np.array_equal(a, b) for a, b in zip((held.W, held.b, held.h), before, strict=True))
    assert not np.array_equal(sim.population.W, held.W)


def plant(sim, pid: str) -> None:
    pop = sim.population
    pop.W[pop.slots_of([pid])[0], 3, 7] = np.nan


def test_a_step_not_finite_ends_the_burst_and_the_run_decides(ends):
    stop = world(20, 2000.0, seed=4)
    stop.run(30)
    plant(stop, "2")
    with pytest.raises(ModelDiverged, match="step 30: loss of particle 2 is not finite"):
        stop.run(5)
    assert ends["not finite"] == 1
    restore, ref = (world(20, 2000.0, seed=4, mode="restore") for _ in range(2))
    for sim in (restore, ref):
        sim.run(30)
        plant(sim, "2")
    restore.run(60)
    for _ in range(60):
        ref.step()
    assert state(restore) == state(ref)
    assert restore.divergence_summary()["restores"][0]["step"] == 30


def test_the_finiteness_proof_is_the_loop_s_two_passes():
    n = 3
    W, b, h = np.zeros((n, 26, 28)), np.zeros((n, 26)), np.zeros((n, 24))
    rows = [np.zeros((n, 2)) for _ in range(5)]
    rows[3], rows[4] = np.zeros((n, 4)), np.zeros((n, 4))
    gn = np.zeros(n)

    def proven():
        return burst._proven((W, b, h, *rows, gn))

    assert proven()
    gn[1] = np.nan  # a NaN gradient norm beside a finite W: the checked fields decide
    assert proven()
    W[2, 0, 0] = np.inf
    assert not proven()
    W[2, 0, 0], gn[1], b[0, 3] = 0.0, 0.0, np.nan
    assert not proven()


@pytest.mark.parametrize("every", [7, 1])
def test_the_command_line_run_writes_the_same_outputs_as_single_steps(every, tmp_path, ends):
    """trace and FCD every 7th step (bursts up to each row, the row's step a burst of its
    own) and every step (a burst a step, each with its row), checkpoints every 40: every
    file of the run as without the lane."""
    argv = f"kinematic --n 30 --size 3000 --steps 150 --trace-every {every}"
    argv += " --checkpoint-every 40 --quiet"
    main([*argv.split(), "--out", str(tmp_path / "bursts")])
    assert ends["steps"] > (100 if every == 1 else 20)
    with pytest.MonkeyPatch.context() as m:
        m.setattr(coupling_module.lane, "run", lambda c, limit: None)
        main([*argv.split(), "--out", str(tmp_path / "steps")])
    same_outputs(tmp_path / "steps", tmp_path / "bursts")


def same_outputs(a, b) -> None:
    """Every parquet file's bytes and every checkpoint's arrays of two run folders."""
    files = sorted(a.iterdir())
    assert [f.name for f in files] == sorted(f.name for f in b.iterdir())
    for f in files:
        if f.suffix == ".parquet":
            assert f.read_bytes() == (b / f.name).read_bytes(), f.name
        elif f.suffix == ".npz":
            x, y = np.load(f), np.load(b / f.name)
            for k in x.files:
                if k != "meta":
                    assert np.array_equal(x[k], y[k]), (f.name, k)


@pytest.mark.parametrize("scenario", ["polygon", "mixed", "city", "crossing", "road-speeds"])
def test_sumo_steps_in_the_lane_give_the_outputs_of_single_steps(scenario, tmp_path, ends):
    """SUMO takes one step at a time, so a lane step there is one compiled call between
    libsumo's calls: open where the learners sense nobody (polygon: alone in SUMO; a
    city whose traffic passes mostly beyond the reach, some of it within) and beside
    SUMO's own traffic (crossing: its cars where SUMO's step put them; road-speeds: 78
    model steps a SUMO step, its cars and persons moving at their velocity between),
    closed to two policies (mixed: learners and ORCA); trace, FCD, loss and checkpoints
    as with step() each."""
    cfg = f"scenarios/{scenario}.sumocfg"
    if scenario == "city":
        cfg = str(bench_city.city(tmp_path / "city", 0.3, 120.0)["bridge"])
    argv = [cfg, "--steps", "100", "--trace-every", "4", "--checkpoint-every", "25", "--quiet"]
    drifted = []
    with pytest.MonkeyPatch.context() as m:
        drift = SubstepBackend.drift
        m.setattr(
            SubstepBackend, "drift", lambda b: drifted.append(len(b._base.sensed)) or drift(b)
        )
        main(["run", *argv, "--out", str(tmp_path / "lane")])
    drifted = [d for d in drifted if d]
    opened = ends["steps"] + ends["arrival"] + ends["far"]
    assert opened > 40 if scenario != "mixed" else opened == 0
    ends.clear()
    with pytest.MonkeyPatch.context() as m:
        m.setattr(coupling_module.lane, "run", lambda c, limit: None)
        main(["run", *argv, "--out", str(tmp_path / "steps")])
    same_outputs(tmp_path / "steps", tmp_path / "lane")
    summaries = []
    for d in ("steps", "lane"):
        s = json.loads((tmp_path / d / "summary.json").read_text())
        del s["wall_time_s"], s["steps_per_s"], s["config"]["output"]["out"]
        summaries.append(s)
    assert summaries[0] == summaries[1]
    assert summaries[0]["learner_speed_mps"]["mean"] > 0  # (the speeds the lane wrote)
    if scenario == "city":  # some of its traffic came within the reach, most did not
        sensed, departed = (sum(summaries[0][k].values()) for k in ("sensed", "departed"))
        assert 0 < sensed < departed / 4
    if scenario in ("crossing", "road-speeds"):  # the lane took SUMO's bodies along
        assert len(drifted) > 10 and summaries[0]["sensed"]["vehicles"] > 0


def drifting_world(k: int, n: int = 10, size: float = 1500.0) -> Coupling:
    """n learners at the paper's model under K = ``k`` sub-steps of a standalone host whose
    eight scripted bodies (cars and persons in turn) cross the square at (0.7, 0.1) units
    a model step."""
    cfg = RunConfig(model=ModelConfig(), world=WorldConfig(n=n, size=size), seed=0)
    w, m = cfg.world, 8
    r = np.column_stack((np.linspace(-600.0, 900.0, m), np.full(m, 0.8 * size)))
    v = np.tile([0.7, 0.1], (m, 1))
    names = [f"car_{i}" if i % 2 else f"{contacts.PERSON_PREFIX}{i}" for i in range(m)]
    ids = np.array(names, dtype=object)
    cars = Bodies(ids, r, v, v / math.hypot(0.7, 0.1), np.full(m, 260.0), np.full(m, 100.0))
    eps = cfg.model.eps
    host = KinematicBackend([str(i) for i in range(n)], w.car_length, w.car_width, k * eps, cars)

    def sizes(ids):
        return np.full(len(ids), w.car_length), np.full(len(ids), w.car_width)

    return Coupling(SubstepBackend(host, k, 1.0, eps, sizes), cfg)


def test_bodies_drifting_between_host_steps_give_the_bits_of_single_steps(ends):
    """Sub-steps beside a host's moving bodies: bursts up to the host's step carry them
    at their velocity and tally the learners' contacts with them (a person's apart); the
    state, the tallies with each kind and the learners' speeds as with step() each."""
    one, bursts = drifting_world(5), drifting_world(5)
    for _ in range(600):
        one.step()
    ends.clear()
    stepped = []
    step = Coupling.step
    with pytest.MonkeyPatch.context() as m:
        m.setattr(Coupling, "step", lambda c: stepped.append(1) or step(c))
        bursts.run(600)
    assert state(bursts) == state(one)
    c = one.metrics.collisions
    assert c.sensed_events > c.person_events > 0 and c.person_pair_steps > 50
    assert ends["steps"] > 20 and len(stepped) < c.sensed_pair_steps / 20
    speeds = [sim.backend.end_report()["learner_speed_mps"] for sim in (one, bursts)]
    assert speeds[0] == speeds[1] and speeds[0]["learner_steps"] == 6000


def test_a_host_s_learner_loss_in_a_lane_step_gets_its_step(ends):
    """What the host's step did to a learner (SUMO: bridge.sumo.losses) is tagged with
    the step, as after Coupling.step."""
    sim = world(20, 2000.0)
    sim.run(5)
    event, events = {"id": "3"}, []
    sim._new_losses = lambda: [events.pop()] if events else []
    events.append(event)
    ends.clear()
    assert sim.advance(1) == 1 and ends["steps"] == 1
    assert event["step"] == 5 and sim.step_index == 6


def test_the_jit_burst_makes_the_dispatchers_once(monkeypatch):
    """Without the install's build the burst runs JIT-compiled; making numba's dispatchers
    (jit.load, a walk over every bridge module) is the first call's, not every call's."""
    monkeypatch.setattr(kernels, "has_built_step", lambda cfg: False)
    sim = world(20, 2000.0)
    sim.run(10)
    calls = []
    monkeypatch.setattr(burst.aot, "load", lambda *a: calls.append(a))
    sim.run(10)
    assert sim.step_index == 20 and calls == []
