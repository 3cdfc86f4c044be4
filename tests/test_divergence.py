"""A particle whose network overflows: the run stops (default) or, with on_diverge =
restore, that particle alone gets its admission network back and the run goes on."""

import json
from pathlib import Path

import numpy as np
import pytest

from bridge import ModelDiverged, RunConfig, WorldConfig, kinematic_world
from bridge.cli import main
from bridge.core.config import ModelConfig, OutputConfig
from bridge.core.errors import ConfigError
from bridge.core.variants import get_variant
from bridge.model.network import init_parameters
from bridge.sim.standalone import resume_kinematic

N, SEED, K = 6, 4, 2  # particle K (id "2") is the one that overflows


def config(mode: str = "restore", **world) -> RunConfig:
    return RunConfig(
        world=WorldConfig(n=N, size=1500, **world), seed=SEED, output=OutputConfig(on_diverge=mode)
    )


def admitted() -> tuple[np.ndarray, np.ndarray]:
    """The networks the run's particles get at admission, drawn here from the run's
    network stream as MODEL.md section 11 pins it (the seed's second child)."""
    net = np.random.default_rng(np.random.SeedSequence(SEED).spawn(2)[1])
    return init_parameters(net, N)


def plant(sim, pid: str) -> None:
    """An overflow: NaN in one weight of particle ``pid``'s W before the next step."""
    pop = sim.population
    pop.W[pop.slots_of([pid])[0], 3, 7] = np.nan


def test_restore_gives_that_particle_alone_its_admission_network(capsys):
    W0, b0 = admitted()
    sim, ref = kinematic_world(config()), kinematic_world(config("stop"))
    sim.run(30)
    ref.run(30)
    plant(sim, str(K))
    rec, expect = sim.step(), ref.step()
    pop = sim.population
    k = pop.slots_of([str(K)])[0]
    assert np.array_equal(pop.W[k], W0[K]) and np.array_equal(pop.b[k], b0[K])
    assert not pop.h[k].any()
    # its move of this step: none; the backend holds its state of the step's start
    assert np.array_equal(rec.r_next[K], rec.r[K]) and np.array_equal(rec.v_next[K], rec.v[K])
    assert np.array_equal(sim.backend.read().learners.r[K], rec.r[K])
    assert np.isnan(rec.loss[K]).all() and np.isfinite(sim.metrics.last).all()
    others = np.arange(N) != K
    assert np.array_equal(rec.r_next[others], expect.r_next[others])
    for name in ("W", "b", "h"):
        got, want = getattr(pop, name), getattr(ref.population, name)
        assert np.array_equal(got[others], want[others]), name
    event = {"id": str(K), "step": 30, "field": "loss", "count": 1}
    assert sim.divergence_summary()["restores"] == [event]
    sim.run(200)  # goes on, finite, and says it once
    assert sim.divergence_summary()["restores"] == [event]
    assert all(np.isfinite(getattr(sim.population, q)).all() for q in ("W", "b", "h"))
    assert np.isfinite(sim.backend.read().learners.r).all()
    lines = [x for x in capsys.readouterr().err.splitlines() if "bridge: warning:" in x]
    assert len(lines) == 1 and "loss of particle 2 is not finite" in lines[0]


def test_stop_mode_stops_as_before():
    sim = kinematic_world(config("stop"))
    sim.run(30)
    plant(sim, str(K))
    with pytest.raises(ModelDiverged, match="step 30: loss of particle 2 is not finite"):
        sim.step()
    assert sim.divergence_summary() == {}


def test_restores_survive_a_checkpoint_and_resume(tmp_path):
    """The initial networks and the restore record come back with a resume: a particle
    that overflows after it gets its admission network, its count goes on."""
    W0, b0 = admitted()
    sim = kinematic_world(config())
    sim.run(10)
    plant(sim, str(K))
    sim.run(10)
    sim.checkpoint(tmp_path / "checkpoint-20.npz")
    back = resume_kinematic(tmp_path / "checkpoint-20.npz", config())
    for pid in (str(K), "4"):
        plant(back, pid)
        back.step()
        k = back.population.slots_of([pid])[0]
        assert np.array_equal(back.population.W[k], W0[int(pid)])
        assert np.array_equal(back.population.b[k], b0[int(pid)])
    events = back.divergence_summary()["restores"]
    assert [(e["id"], e["step"], e["count"]) for e in events] == [
        (str(K), 10, 1),
        (str(K), 20, 2),
        ("4", 21, 1),
    ]
    with pytest.raises(ConfigError, match="keeps no initial networks"):
        stopped = kinematic_world(config("stop"))
        stopped.run(3)
        stopped.checkpoint(tmp_path / "checkpoint-3.npz")
        resume_kinematic(tmp_path / "checkpoint-3.npz", config())


DIVERGES = "kinematic --eta 50 --n 10 --size 1500 --quiet --on-diverge restore".split()


def test_a_resumed_restoring_run_equals_the_unbroken_one(tmp_path):
    """eta = 50 overflows a particle by step 300 (stop: diverged); with restore, a run
    resumed from step 200 keeps restoring and ends as the unbroken run (its restores,
    loss rows and last checkpoint)."""
    a, b = tmp_path / "a", tmp_path / "b"
    assert main([*DIVERGES, "--steps", "300", "--out", str(a)]) == 0
    assert main([*DIVERGES, "--steps", "200", "--out", str(b)]) == 0
    resume = ["kinematic", "--steps", "300", "--quiet", "--resume", str(b / "checkpoint-200.npz")]
    assert main(resume) == 0
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    assert sa["restores"] and sb["restores"] == sa["restores"]
    assert sb["config"]["output"]["on_diverge"] == "restore"
    assert "network restore" in sb["message"]
    with np.load(a / "checkpoint-300.npz") as za, np.load(b / "checkpoint-300.npz") as zb:
        for name in ("W", "b", "h", "r", "v"):
            assert np.array_equal(za[name], zb[name]), name
    stop = [x for x in DIVERGES if x not in ("--on-diverge", "restore")]
    assert main([*stop, "--steps", "300", "--out", str(tmp_path / "c")]) == 1


def test_the_settings_parse(tmp_path, capsys):
    lasting = get_variant("lasting").apply(ModelConfig())
    assert lasting.recurrence == "settle-3" and lasting.inputs == "log1p"
    assert (lasting.grad_clip, lasting.lambda1, lasting.lambda2) == (1.0, 3e7, 3e7)
    out = tmp_path / "set"
    argv = ["kinematic", "--variant", "lasting", "--n", "3", "--steps", "2", "--quiet"]
    assert main([*argv, "--set", "on_diverge=restore", "--out", str(out)]) == 0
    saved = json.loads((out / "summary.json").read_text())
    assert saved["config"]["output"]["on_diverge"] == "restore"
    assert saved["config"]["model"]["recurrence"] == "settle-3" and saved["restores"] == []
    assert main([*argv, "--set", "on_diverge=maybe", "--out", str(tmp_path / "x")]) == 2
    assert "--set on_diverge: on_diverge must be stop or restore" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([*argv, "--on-diverge", "maybe"])
    with pytest.raises(ConfigError):
        OutputConfig(on_diverge="continue")


def test_the_lasting_screen_picks_the_first_candidate_whose_seeds_all_complete():
    from bridge.experiments import lasting

    names = [c[0] for c in lasting.CANDIDATES]

    def rows(failing):
        return [
            {
                "candidate": c,
                "seed": s,
                "status": "diverged" if (c, s) in failing else "completed",
                "steps_done": lasting.SCREEN_STEPS // 3
                if (c, s) in failing
                else lasting.SCREEN_STEPS,
            }
            for c in names
            for s in lasting.SEEDS
        ]

    assert lasting.pick(rows(set())) == names[0] == "settle-3"
    assert lasting.pick(rows({(names[0], 2)})) == names[1]
    assert lasting.pick(rows({(c, 0) for c in names})) is None
    assert lasting.command(("--variant", "lasting"), 1, 10, Path("nowhere"))[3:7] == [
        "kinematic",
        "--variant",
        "lasting",
        "--seed",
    ]


def test_a_restore_in_a_mixed_run_touches_only_that_learner():
    """Learners beside straight drivers (one group each): the overflowing learner alone is
    restored, its row left out of the mean loss, the others' rows as they were."""
    from bridge.sim.backend import KinematicBackend
    from bridge.sim.coupling import Coupling

    W0, b0 = admitted()
    ids = [str(i) for i in range(N)]
    kinds = {i: ("straight" if int(i) % 2 else "learned") for i in ids}

    def mixed():
        return Coupling(
            KinematicBackend(ids, 260.0, 140.0),
            config(),
            assign=lambda got: [kinds[i] for i in got],
            uses=("straight",),
        )

    sim, ref = mixed(), mixed()
    sim.run(5)
    ref.run(5)
    plant(sim, "4")
    rec, expect = sim.step(), ref.step()
    k = sim.population.slots_of(["4"])[0]
    assert np.array_equal(sim.population.W[k], W0[4]) and np.array_equal(sim.population.b[k], b0[4])
    assert [e["id"] for e in sim.divergence_summary()["restores"]] == ["4"]
    others = np.array([i != "4" for i in rec.ids])
    assert np.array_equal(rec.r_next[others], expect.r_next[others])
    assert np.array_equal(rec.r_next[~others], rec.r[~others])
    learners = np.array([kinds[i] == "learned" and i != "4" for i in rec.ids])
    assert np.allclose(sim.metrics.last, rec.loss[learners].mean(0), rtol=1e-14, atol=0)


def test_initial_networks_are_drawn_again_bit_for_bit_from_a_large_batch():
    """A particle's admission network comes back from its batch's stream state alone,
    also from a batch of 3000 (2.2e6 draws: the regeneration skips in chunks), and from
    a checkpoint's JSON of it; a given (layout) network is kept as given."""
    from bridge.model.population import Origins

    rng = np.random.default_rng(11)
    origins = Origins()
    ids = [f"p{i}" for i in range(3000)]
    W, b = origins.draw(rng, ids)
    later = origins.draw(rng, ["q"])
    origins.keep(["g"], W[:1] + 1.0, b[:1])
    back = Origins(json.loads(json.dumps(origins.state())))
    for i in (0, 1, 1441, 2999):
        got = back.initial(f"p{i}")
        assert np.array_equal(got[0], W[i]) and np.array_equal(got[1], b[i])
    assert np.array_equal(back.initial("q")[1], later[1][0])
    assert np.array_equal(back.initial("g")[0], W[0] + 1.0)
    back.forget(ids)
    assert len(back.batches) == 1


def test_a_scenario_cannot_set_the_run_s_divergence_choice(tmp_path, capsys):
    """``on_diverge`` is the command's choice: a vType param naming it is refused in one
    line (it would otherwise be parsed and silently ignored); ``--set`` takes it."""
    folder = tmp_path / "scn"
    folder.mkdir()
    root = Path(__file__).resolve().parents[1]
    for f in (root / "scenarios").glob("polygon.*"):
        (folder / f.name).write_text(f.read_text().replace("../nets/", str(root / "nets") + "/"))
    add = folder / "polygon.add.xml"
    param = '<param key="bridge.eta" value="0.5"/>'
    add.write_text(
        add.read_text().replace(param, param + '<param key="bridge.on_diverge" value="restore"/>')
    )
    cfg = str(folder / "polygon.sumocfg")
    argv = ["run", cfg, "--steps", "2", "--quiet", "--out"]
    assert main([*argv, str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err
    assert "param bridge.on_diverge: a run's option, not a scenario's" in err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "a").exists()
    add.write_text(add.read_text().replace('<param key="bridge.on_diverge" value="restore"/>', ""))
    assert main([*argv, str(tmp_path / "b"), "--set", "on_diverge=restore"]) == 0
    saved = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert saved["config"]["output"]["on_diverge"] == "restore"
