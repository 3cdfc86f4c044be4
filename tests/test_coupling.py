import numpy as np
import pytest

from bridge import ModelDiverged, RunConfig, WorldConfig, kinematic_world
from bridge.backend import Bodies
from bridge.config import ModelConfig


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
    dests, arrived_at = [], []
    for k in range(3000):
        rec = sim.step()
        dests.append(rec.dest[0].copy())
        if rec.arrived[0]:
            arrived_at.append(k)
            assert np.hypot(*(rec.r_next[0] - rec.dest[0])) <= 130
    assert len(arrived_at) >= 2
    k = arrived_at[0]
    assert not np.array_equal(dests[k], dests[k + 1])
    assert sim.metrics.arrivals == len(arrived_at)
    assert sim.metrics.trip_times[0] == arrived_at[0] + 1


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
    wall = Bodies(np.array(["s"], dtype=object), np.array([[x, y]]), np.zeros((1, 2)),
                  np.array([[1.0, 0.0]]), np.array([260.0]), np.array([140.0]))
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


def test_parameter_buffers_are_recycled_but_never_under_a_holder():
    sim = kinematic_world(RunConfig(world=WorldConfig(n=6), seed=2))
    sim.step()
    first = id(sim.population.W)
    sim.step()
    sim.step()
    assert id(sim.population.W) == first  # recycled: nobody held it
    held = sim.population.W
    kept = held.copy()
    for _ in range(4):
        sim.step()
    assert np.array_equal(held, kept)  # a reference the user keeps keeps its values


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
