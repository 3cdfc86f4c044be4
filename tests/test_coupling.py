import numpy as np
import pytest

from bridge import ModelDiverged, RunConfig, WorldConfig, kinematic_world
from bridge.core.config import ModelConfig
from bridge.sim import checkpoint
from bridge.sim.backend import Bodies, KinematicBackend
from bridge.sim.coupling import Coupling
from bridge.sim.standalone import resume_kinematic


def test_single_particle_drives_straight_to_its_destination_at_the_optimum():
    sim = kinematic_world(RunConfig(world=WorldConfig(n=1, size=40000), seed=3))
    for _ in range(400):
        rec = sim.step()
    to = rec.dest[0] - rec.r[0]
    cos = rec.v_next[0] @ to / np.linalg.norm(to) / np.linalg.norm(rec.v_next[0])
    assert cos > 1 - 1e-9
    # optimum of -s + (1 - s^2)^-1/2 over the speed s: 0.6470 at s = 0.5636
    assert abs(rec.loss[0, 0] - 0.646984) < 1e-5
    assert abs(np.linalg.norm(rec.v_next[0]) - 0.56362) < 1e-3


def test_arrival_redraws_destination_and_counts_trip():
    cfg = RunConfig(world=WorldConfig(n=1, size=600, arrival_radius=130), seed=1)
    sim = kinematic_world(cfg)
    dests, arrived_at, first_trip = [], [], None
    for k in range(3000):
        rec = sim.step()
        dests.append(rec.dest[0].copy())
        if rec.arrived[0]:
            arrived_at.append(k)
            first_trip = sim.metrics.last_trips[0] if first_trip is None else first_trip
            assert np.hypot(*(rec.r_next[0] - rec.dest[0])) <= 130
    assert len(arrived_at) >= 2
    k = arrived_at[0]
    assert not np.array_equal(dests[k], dests[k + 1])
    assert sim.metrics.arrivals == len(arrived_at)
    assert first_trip == arrived_at[0] + 1


def test_spawn_positions_never_overlap():
    sim = kinematic_world(RunConfig(world=WorldConfig(n=50), seed=7))
    r = sim.backend.read().learners.r
    d = np.hypot(*(r[:, None] - r[None]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    assert d.min() >= 260.0
    v = sim.backend.read().learners.v
    assert np.all(v == 0)


def test_sensed_bodies_push_the_learner():
    # a sensed car parked in front of a learner changes its inputs and its motion
    cfg = RunConfig(world=WorldConfig(n=1, size=40000), seed=3)
    free = kinematic_world(cfg).step()
    x, y = free.r[0] + 300 * free.heading[0]
    wall = Bodies(
        np.array(["s"], dtype=object),
        np.array([[x, y]]),
        np.zeros((1, 2)),
        np.array([[1.0, 0.0]]),
        np.array([260.0]),
        np.array([140.0]),
    )
    blocked = kinematic_world(cfg, sensed=wall).step()
    assert np.isclose(blocked.inputs[0, 0], 1e6 / 300**3)
    assert not np.allclose(blocked.v_next, free.v_next)


def test_particles_join_and_leave_by_slot():
    sim = kinematic_world(RunConfig(world=WorldConfig(n=3), seed=0))
    sim.step()
    sim.backend.remove(["1"])
    rec = sim.step()
    assert rec.ids.tolist() == ["0", "2"]
    assert sim.population.alive_ids == ["0", "2"]
    sim.backend.add(["new"])
    sim.step()  # spawned at the end of this step
    rec = sim.step()
    assert rec.ids.tolist() == ["0", "2", "new"]
    assert sim.population.slots_of(["new"]).tolist() == [1]  # the freed slot
    k = sim.population.slots_of(["new"])[0]
    assert not np.allclose(sim.population.W[k], 0)
    assert np.all(rec.v[2] == 0)  # placed at rest, first seen at its spawn


def test_divergence_names_step_and_particle():
    cfg = RunConfig(model=ModelConfig(eta=50), world=WorldConfig(n=10, size=1500), seed=0)
    sim = kinematic_world(cfg)
    with pytest.raises(ModelDiverged) as e:
        sim.run(500)
    assert e.value.step == sim.step_index
    assert str(e.value).startswith(f"model diverged at step {e.value.step}: ")
    assert f"of particle {e.value.particle} is not finite" in str(e.value)


def test_parameter_buffers_alternate_between_two_sets_the_coupling_owns():
    sim = kinematic_world(RunConfig(world=WorldConfig(n=6), seed=2))
    seen = []
    for _ in range(6):
        sim.step()
        seen.append(sim._pop.W)  # the private name: reading sim.population would lend it
    assert seen[1] is seen[3] is seen[5] and seen[2] is seen[4] and seen[1] is not seen[2]


def test_no_array_that_someone_holds_is_written_again(tmp_path):
    """Records, the population handed out mid-run and a resume's state keep their values
    while the coupling goes on recycling its own buffers."""
    cfg = RunConfig(world=WorldConfig(n=6), seed=2)
    held = []  # (array someone holds, its values when taken)

    def keep(*arrays):
        held.extend((a, a.copy()) for a in arrays)

    def run(sim, steps, lend_at):
        for k in range(steps):
            rec = sim.step()
            keep(
                rec.r,
                rec.v,
                rec.heading,
                rec.dest,
                rec.inputs,
                rec.loss,
                rec.r_next,
                rec.v_next,
                rec.heading_next,
            )
            if k in lend_at:
                pop = sim.population
                keep(pop.W, pop.b, pop.h, pop.dest)

    sim = kinematic_world(cfg)
    run(sim, 9, lend_at=(1, 4))
    sim.checkpoint(tmp_path / "checkpoint.npz")
    arrays, meta, _ = checkpoint.load_state(tmp_path / "checkpoint.npz")
    state = checkpoint.restored_state(arrays, meta, cfg)
    keep(state["population"].W, state["population"].b, state["population"].h)
    w = cfg.world
    backend = KinematicBackend([], w.car_length, w.car_width, cfg.model.eps, frame=state["step"])
    backend.restore([str(i) for i in arrays["ids"]], arrays["r"], arrays["v"], arrays["heading"])
    run(Coupling(backend, cfg, state=state), 7, lend_at=(3,))
    assert all(np.array_equal(a, values) for a, values in held)


def test_snapshots_of_one_set_of_bodies_share_read_only_sizes():
    """The standalone world hands every snapshot the same size arrays while nobody joins
    or leaves, so none may be written through one snapshot into the next."""
    w = WorldConfig(n=3)
    sim = kinematic_world(RunConfig(world=w, seed=0))
    first = sim.backend.read().learners
    sim.step()
    later = sim.backend.read().learners
    assert later.length.tolist() == [w.car_length] * 3
    assert later.width.tolist() == [w.car_width] * 3
    for a in (first.length, first.width):
        with pytest.raises(ValueError, match="read-only"):
            a[0] = 1.0


def test_step_record_destinations_are_the_step_s_and_cannot_change_the_state():
    sim = kinematic_world(RunConfig(world=WorldConfig(n=6, size=1500), seed=2))
    for _ in range(5000):
        rec = sim.step()
        if rec.arrived.any():
            break
    k = int(np.flatnonzero(rec.arrived)[0])
    kept = rec.dest.copy()
    assert np.hypot(*(rec.r_next[k] - rec.dest[k])) <= sim.config.world.arrival_radius
    assert not np.array_equal(sim.population.dest[k], rec.dest[k])  # redrawn, not in place
    sim.step()
    assert np.array_equal(rec.dest, kept)
    with pytest.raises(ValueError):
        rec.dest[0] = (0.0, 0.0)


def _destination_runs(recs):
    """(first step, last step) of each destination the car used, from the records alone."""
    runs, start = [], 0
    for k in range(1, len(recs)):
        if not np.array_equal(recs[k].dest[0], recs[k - 1].dest[0]):
            runs.append((start, k - 1))
            start = k
    return runs


def test_one_car_arrives_on_the_position_after_the_move_with_exact_trip_times():
    cfg = RunConfig(world=WorldConfig(n=1, size=500, arrival_radius=130), seed=1)
    sim = kinematic_world(cfg)
    recs, trip_times = [], []
    for _ in range(4000):
        recs.append(sim.step())
        trip_times += sim.metrics.last_trips
    # arrival is decided on r(t + eps): the step whose move ends within the radius, not
    # the step after it (whose r(t) is the same point)
    after = np.array([np.hypot(*(rec.r_next[0] - rec.dest[0])) for rec in recs])
    arrived_at = [k for k, rec in enumerate(recs) if rec.arrived[0]]
    assert arrived_at == np.flatnonzero(after <= 130).tolist()
    assert len(arrived_at) >= 4
    # the destination changes right after each arrival, never otherwise
    runs = _destination_runs(recs)
    assert [last for _, last in runs] == arrived_at[: len(runs)]
    # a trip time counts the steps that used the destination (spawn at step 0)
    assert trip_times == [last - first + 1 for first, last in runs]
    assert trip_times[0] == arrived_at[0] + 1
    assert trip_times[1:] == np.diff(arrived_at).tolist()
    assert sim.metrics.summary()["mean_trip_time"] == float(np.mean(trip_times))


def test_kinematic_resume_across_arrivals_restores_trip_clocks_and_streams(tmp_path):
    cfg = RunConfig(world=WorldConfig(n=3, size=500, arrival_radius=130), seed=4)
    total, cut = 3000, 1200
    full = kinematic_world(cfg)
    recs = [full.step() for _ in range(total)]
    part = kinematic_world(cfg)
    part.run(cut)
    part.checkpoint(tmp_path / "checkpoint.npz")
    resumed = resume_kinematic(tmp_path / "checkpoint.npz", cfg)
    rest = [resumed.step() for _ in range(total - cut)]
    # what makes the test able to fail: arrivals after the cut draw from the world stream,
    # and one of them ends a trip whose destination was drawn after step 0, before the cut
    drawn_at = {}
    last_draw = np.zeros(cfg.world.n, np.int64)
    for k, rec in enumerate(recs):
        for i in np.flatnonzero(rec.arrived):
            drawn_at.setdefault(k, []).append((i, int(last_draw[i])))
            last_draw[i] = k + 1
    after_cut = [(k, i, d) for k, v in drawn_at.items() if k >= cut for i, d in v]
    assert after_cut and any(0 < d < cut for _, _, d in after_cut)
    for a, b in zip(recs[cut:], rest, strict=True):
        for f in ("r", "v", "heading", "dest", "inputs", "loss", "r_next", "arrived"):
            assert np.array_equal(getattr(a, f), getattr(b, f)), (a.step, f)
    assert resumed.metrics.trip_steps == full.metrics.trip_steps
    assert resumed.metrics == full.metrics
    assert resumed.metrics.summary() == full.metrics.summary()
    assert np.array_equal(resumed.population.dest_step, full.population.dest_step)
    assert resumed.rng_world.bit_generator.state == full.rng_world.bit_generator.state


def test_inputs_are_the_invariants_at_t_with_moving_sensed_bodies():
    """x(t) from the state at t: the learners' r(t) and the sensed bodies where they are
    at t (they move r += eps v), computed here from the formulas of MODEL.md."""
    cfg = RunConfig(world=WorldConfig(n=2, size=1500), seed=5)
    s0 = np.array([[700.0, 750.0], [800.0, 600.0]])
    sv = np.array([[0.7, 0.1], [-0.2, 0.6]])
    sensed = Bodies(
        np.array(["s0", "s1"], dtype=object),
        s0,
        sv,
        sv / np.hypot(*sv.T)[:, None],
        np.full(2, 260.0),
        np.full(2, 140.0),
    )
    sim = kinematic_world(cfg, sensed=sensed)
    prev = None
    for t in range(40):
        rec = sim.step()
        at_t = s0 + t * sv
        np.testing.assert_allclose(rec.sensed.r, at_t, rtol=1e-13)  # r += eps v, summed
        if prev is not None:
            np.testing.assert_array_equal(rec.r, prev.r_next)
        br, bv = np.concatenate((rec.r, at_t)), np.concatenate((rec.v, sv))
        expect = np.zeros((2, 4))
        for i in range(2):
            dr = rec.r[i] - np.delete(br, i, 0)
            dv = rec.v[i] - np.delete(bv, i, 0)
            d = np.hypot(*dr.T)
            to = rec.r[i] - rec.dest[i]
            expect[i] = (
                1e6 * np.sum(d**-3.0),
                -1e6 * np.sum((dv * dr).sum(1) / d**4),
                rec.v[i] @ to / np.hypot(*to),
                np.hypot(*rec.v[i]),
            )
        np.testing.assert_allclose(rec.inputs, expect, rtol=1e-11, atol=1e-15)
        prev = rec
    assert np.abs(prev.inputs[:, 1]).min() > 1e-4  # phi2 really sees the relative motion


def test_the_quick_finiteness_proof_falls_back_to_the_checked_fields():
    """A policy's quick_checked fields prove its checked ones finite; where the proof
    fails (grad_norm NaN), the checked fields decide: the run goes on if they are
    finite, and stops naming the first that is not."""
    from bridge.policies.base import PolicyOutput
    from bridge.policies.learned import LearnedPolicy

    sim = kinematic_world(RunConfig(world=WorldConfig(n=4), seed=0))
    n = 4
    ok, nan_norm = np.zeros((n, 2)), np.array([0.0, np.nan, 0.0, 0.0])
    out = PolicyOutput(
        ok,
        ok,
        ok,
        np.zeros((n, 4)),
        np.zeros((n, 4)),
        np.zeros((n, 26, 28)),
        np.zeros((n, 26)),
        np.zeros((n, 24)),
        nan_norm,
    )

    class Quick:
        checked = ("loss", "W", "b", "h", "v_next", "r_next")
        quick_checked = ("loss", "grad_norm", "b", "h", "v_next", "r_next")

    ids = np.array(["a", "b", "c", "d"])
    sim._check_finite(out, ids, Quick())  # the proof fails, W is finite: goes on
    searched = []
    sim._culprit = lambda *a: searched.append(a)  # the numpy search, ~8x the compiled pass
    sim._check_finite(out, ids, Quick())
    assert searched == []  # a compiled pass over the checked fields decided
    del sim._culprit
    out.W[2, 3, 4] = np.nan
    with pytest.raises(ModelDiverged, match="W of particle c is not finite"):
        sim._check_finite(out, ids, Quick())
    assert LearnedPolicy(RunConfig()).quick_checked[1] == "grad_norm"
    assert LearnedPolicy(RunConfig(model=ModelConfig(kernel="torch"))).quick_checked is None


def test_each_sensed_body_reaches_the_policy_with_its_kind(monkeypatch):
    from bridge.policies.learned import LearnedPolicy

    seen = []
    step = LearnedPolicy.step
    monkeypatch.setattr(
        LearnedPolicy, "step", lambda self, inp: (seen.append(inp), step(self, inp))[1]
    )
    sensed = Bodies(
        np.array(["bus", "person:ped"], dtype=object),
        np.array([[500.0, 500.0], [900.0, 900.0]]),
        np.zeros((2, 2)),
        np.array([[1.0, 0.0], [1.0, 0.0]]),
        np.array([260.0, 40.0]),
        np.array([140.0, 40.0]),
    )
    for model, expected in (
        (ModelConfig(), None),  # one kind: nobody reads the kinds
        (ModelConfig(person_lambda1=8e6), [1, 2]),
    ):
        seen.clear()
        cfg = RunConfig(model=model, world=WorldConfig(n=3, size=2000.0), steps=1, seed=2)
        kinematic_world(cfg, sensed=sensed).step()
        got = seen[0].others_kind
        assert (got is None) if expected is None else got.tolist() == expected
