"""The bodies of ``bridge kinematic`` and ``bridge run``: one run with its outputs.

Each takes the command's frozen options (:mod:`bridge.experiments.options`) and returns
the exit status; the command line (:mod:`bridge.cli`) and a sweep's trial
(:func:`bridge.experiments.sweep.run_trial`) call them alike. Neither imports pandas, Ray
or matplotlib.
"""

from __future__ import annotations

import dataclasses
import functools
import gc
import os
import sys
from pathlib import Path

import numpy as np

from bridge.core.config import OutputConfig, RunConfig
from bridge.core.errors import ConfigError, warn
from bridge.experiments.flags import EXIT_FAILED, EXIT_INTERRUPTED
from bridge.experiments.options import KinematicOptions, RunOptions
from bridge.sim import checkpoint
from bridge.sim.coupling import Coupling
from bridge.sim.layout import InitialPlacement
from bridge.sim.presets import preset_run
from bridge.sim.recording import FcdWriter
from bridge.sim.runner import (
    RunResult,
    default_out,
    execute,
    losses_warning,
    prepare_out,
    summary_table,
)
from bridge.sim.standalone import kinematic_world, resume_kinematic
from bridge.sim.substeps import SubstepBackend, SubstepDepartures, resumed_sets
from bridge.sumo.backend import SumoBackend, SumoError
from bridge.sumo.launch import demand_scale
from bridge.sumo.scenario import SumoRun, load_scenario, resolve, scenario_departures


def report(result: RunResult, quiet: bool) -> int:
    """The end of a run on screen (unless ``quiet``) and its exit status: 0 completed,
    1 diverged or failed, 130 interrupted. A run whose host took learners away (SUMO:
    ``lost_learners`` > 0, :mod:`bridge.sumo.losses`) says so on stderr, even when quiet;
    it is still completed (exit 0): its outputs are whole, and each loss is listed."""
    if not quiet:
        print(summary_table(result.summary))
        print(f"outputs in {result.out}")
    warning = losses_warning(result.summary)
    if warning:
        warn(warning)
    if result.status in ("error", "diverged"):
        print(
            f"bridge: error: {result.message} (outputs so far kept in {result.out})",
            file=sys.stderr,
        )
        return EXIT_FAILED
    if result.status == "interrupted":
        print(
            f"bridge: {result.message}; resume from the last checkpoint in {result.out}",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    return 0


def frozen_heap(command):
    """``command`` with the objects alive when it starts (mostly the imported modules':
    torch, numba, scipy and pyarrow hold about a million) left out of the cyclic garbage
    collector's passes until it returns (``gc.freeze``): none of them becomes garbage
    while a run lasts, and a full pass over them cost a 900-step Bologna run 63 ms
    (bench.md round 23). Nested commands leave the outer one's freeze as it is."""

    @functools.wraps(command)
    def frozen(o):
        outer = gc.get_freeze_count() > 0
        if not outer:
            gc.freeze()
        try:
            return command(o)
        finally:
            if not outer:
                gc.unfreeze()

    return frozen


def load_checkpoint(path: Path) -> tuple[dict, dict, RunConfig]:
    """A checkpoint's ``(arrays, meta, config)``; ConfigError if it cannot be read."""
    try:
        return checkpoint.load_state(path)
    except (OSError, ValueError, KeyError) as e:
        raise ConfigError(f"cannot read checkpoint {path}: {e}") from None


# -- bridge kinematic ------------------------------------------------------------------


@frozen_heap
def kinematic_command(o: KinematicOptions) -> int:
    """``bridge kinematic``: the standalone world (a fresh run, a preset, a scenario's
    learners, or a resumed checkpoint) with its trace, FCD, checkpoints and summary."""
    initial, extra, entering, start = None, {}, {}, 0
    target = Path(o.output.out) if o.output.out else default_out()
    if o.resume is not None:
        config, start, target = kinematic_resume(o)
    elif o.scenario is not None:
        config, initial, extra, entering = kinematic_scenario(o)
    else:
        config, initial, extra = kinematic_fresh(o)
    existed = target.exists()
    out = prepare_out(target, config.steps if o.resume is not None else None)
    fcd = FcdWriter(
        out,
        config.output.flush_every,
        config.output.trace_every,
        resume_time=start * config.model.eps if start else None,
    )

    def make(trace):
        try:
            if o.resume is not None:
                return resume_kinematic(Path(o.resume), config, trace=trace, fcd=fcd)
            return kinematic_world(
                config, trace=trace, fcd=fcd, initial=initial, evaluate=o.evaluate, **entering
            )
        except BaseException:
            fcd.abandon()
            raise

    try:
        result = execute(
            make, config, out, start_step=start, backend_name="kinematic", extra_summary=extra
        )
    except BaseException:
        drop_if_unused(out, existed)
        raise
    return report(result, config.output.quiet)


def drop_if_unused(out: Path, existed: bool) -> None:
    """Remove the output folder a command made for a run that never started (left empty:
    its writers dropped what they had opened); a folder the user had made stays."""
    if not existed and out.is_dir() and not any(out.iterdir()):
        out.rmdir()


def kinematic_fresh(o: KinematicOptions) -> tuple[RunConfig, InitialPlacement | None, dict]:
    """A new standalone run: the options' configuration, a preset's world and placement
    where one is given; ``(config, initial placement or None, summary extras)``."""
    config, initial, extra = o.config, None, {}
    if o.variant is not None:
        extra["variant"] = o.variant
    if o.preset is not None:
        config, initial, info = preset_run(o.preset, config)
        if o.on_arrival is not None:
            initial = dataclasses.replace(initial, on_arrival=o.on_arrival)
            info["preset"]["on_arrival"] = o.on_arrival
        extra.update(info)
    elif config.world.route_hold is None:  # no world of its own: the summary says 0
        config = dataclasses.replace(
            config, world=dataclasses.replace(config.world, route_hold=0.0)
        )
    return config, initial, extra


def kinematic_resume(o: KinematicOptions) -> tuple[RunConfig, int, Path]:
    """A checkpoint's run continued to the options' steps: ``(config, start step, output
    folder)``, the folder the checkpoint's unless ``--out`` says otherwise (not made yet)."""
    ckpt = Path(o.resume)
    arrays, _, saved = load_checkpoint(ckpt)
    config = RunConfig(
        model=saved.model,
        world=saved.world,
        output=resumed_output(o.output, saved, o.given),
        steps=o.config.steps,
        seed=saved.seed,
        policy=saved.policy,
    )
    start = int(arrays["step"])
    if config.steps <= start:
        raise ConfigError(
            f"--steps {config.steps} (the new total) is not past the checkpoint's step {start}"
        )
    return config, start, Path(o.output.out) if o.output.out else ckpt.parent


#: what a resumed run keeps from its checkpoint unless its command line gives it: how
#: often it records (a trace every 10 steps goes on every 10 steps, not every step from the
#: checkpoint on), its checkpoints, its FCD's radius and what a divergence does
RESUMED_OUTPUT = ("trace_every", "checkpoint_every", "keep_checkpoints", "fcd_radius", "on_diverge")


def resumed_output(output: OutputConfig, saved: RunConfig, given) -> OutputConfig:
    """A resumed run's outputs: the command line's, with the checkpoint's
    :data:`RESUMED_OUTPUT` wherever the command line does not give them."""
    kept = {k: getattr(saved.output, k) for k in RESUMED_OUTPUT if k not in given}
    return dataclasses.replace(output, **kept)


def kinematic_scenario(
    o: KinematicOptions,
) -> tuple[RunConfig, InitialPlacement | None, dict, dict]:
    """``bridge kinematic --scenario CFG``: the scenario's learners and polygon in the
    standalone world, entering as SUMO departs them. Returns ``(config, layout or None,
    summary extras, kinematic_world's departures and stays)``."""
    scenario = load_scenario(o.scenario)
    run = resolve(scenario, list(o.sets), seed=o.seed, steps=o.steps, output=o.output)
    if len(set((run.policy_of_type or {}).values())) > 1:
        raise ConfigError(
            f"{o.scenario}: learning vTypes with different bridge.policy run "
            "only in bridge run (the standalone world has no vTypes)"
        )
    extra = {
        "scenario": str(Path(o.scenario)),
        "scale_m": run.scale.metres,
        "scale_s": run.scale.seconds,
    }
    if scenario.layouts:
        extra["scenario_ids"] = [lay.id for lay in scenario.layouts]
    extra.update(scenario_extras(run, "bridge kinematic"))
    departures = scenario_departures(scenario, run.stay)
    if run.substeps > 1:
        departures = SubstepDepartures(departures, run.substeps)
    return run.config, run.initial, extra, {"departures": departures}


def scenario_extras(run: SumoRun, command: str) -> dict:
    """What ``summary.json`` records of a resolved scenario's preset, lambdas and warnings;
    each warning also said once on stderr."""
    step = run.scenario.step_length
    extra = {
        "seed_from": run.seed_from,
        "substeps": run.substeps,
        "substeps_auto": run.substeps_auto,
        "step_length_s": step,
        "model_step_s": step / run.substeps,
        "trace_per": "model step" if run.trace_substeps else "SUMO step",
    }
    if run.preset is not None:
        extra["preset"] = run.preset
    if run.lambdas is not None:
        extra["lambdas"] = run.lambdas
    if run.warnings:
        extra["warnings"] = list(run.warnings)
    for note in run.warnings:
        print(f"{command}: warning: {note}", file=sys.stderr)
    return extra


# -- bridge run --------------------------------------------------------------------------


@frozen_heap
def run_command(o: RunOptions) -> int:
    """``bridge run``: the SUMO co-simulation of a scenario with its outputs; a run that
    never started leaves none (and SUMO's start-up error is a usage error)."""
    if o.gui and not os.environ.get("DISPLAY"):
        raise ConfigError(
            "--gui needs a display and $DISPLAY is not set (e.g. run under xvfb-run, or drop --gui)"
        )
    run, resume, target = sumo_run_config(o)
    existed = target.exists()
    out = prepare_out(target, None if resume is None else run.config.steps)
    started = []

    def make(trace):
        coupling = sumo_coupling(run, resume, out, trace, o)
        started.append(True)
        return coupling

    def discard():
        """A run that never started leaves no outputs (execute drops its trace; a resumed
        run's FCD keeps the earlier run's: bridge.sumo.frames)."""
        if resume is None:
            (out / "fcd.parquet").unlink(missing_ok=True)
        drop_if_unused(out, existed)

    start = 0 if resume is None else resume["step"]
    try:
        result = execute(
            make,
            run.config,
            out,
            start_step=start,
            backend_name="sumo",
            extra_summary=sumo_run_summary(o, run),
        )
    except SumoError as e:  # SUMO failed while starting: nothing ran
        if not started:
            discard()
            raise ConfigError(str(e)) from None
        raise
    except BaseException:
        if not started:
            discard()
        raise
    return report(result, run.config.output.quiet)


def sumo_run_config(o: RunOptions) -> tuple[SumoRun, dict | None, Path]:
    """``bridge run``'s resolved scenario, the checkpoint to resume (or None) and the
    output folder; ConfigError for a checkpoint that does not fit the scenario."""
    if o.resume is None:
        run = resolve(
            load_scenario(o.scenario), list(o.sets), seed=o.seed, steps=o.steps, output=o.output
        )
        return run, None, Path(o.output.out) if o.output.out else default_out()
    resume = load_sumo_checkpoint(Path(o.resume), o)
    saved = resume["config"]
    sets = resumed_sets(resume["meta"].get("backend", {}))
    run = resolve(load_scenario(o.scenario), sets, seed=saved.seed, steps=o.steps, output=o.output)
    # the scenario's own geometry; what --set changed (walls, buildings, radii) the saved
    # world keeps, and it is the one resumed
    own = ("n", "polygon", "car_length", "car_width")
    if any(getattr(run.config.world, k) != getattr(saved.world, k) for k in own):
        raise ConfigError(
            f"checkpoint {o.resume} is not from a run of {o.scenario} (its world differs)"
        )
    run = dataclasses.replace(
        run,
        config=RunConfig(
            saved.model,
            saved.world,
            resumed_output(run.config.output, saved, o.given),
            steps=run.config.steps,
            seed=saved.seed,
            policy=saved.policy,
        ),
    )
    if run.config.steps <= resume["step"]:
        k = run.substeps  # --steps counts SUMO steps
        raise ConfigError(
            f"--steps {run.config.steps // k} (the new total) is not past the checkpoint's "
            f"step {resume['step'] / k:g}"
        )
    return run, resume, Path(o.output.out) if o.output.out else Path(o.resume).parent


def sumo_run_summary(o: RunOptions, run: SumoRun) -> dict:
    """What ``summary.json`` records of the scenario beyond the run's configuration (and
    the scenario's warnings, said on stderr once)."""
    extra = {
        "scenario": str(Path(o.scenario)),
        "sumo_args": list(o.sumo_args),
        "scale_m": run.scale.metres,
        "scale_s": run.scale.seconds,
        "stay_s": run.stay,
        "sense_m": "all" if run.sense_m is None else run.sense_m,
        **scenario_extras(run, "bridge run"),
    }
    if run.policy_of_type:
        extra["policy_of_type"] = run.policy_of_type
    scale = demand_scale(o.sumo_args, run.scenario.demand_scale)
    if scale != 1:
        note = (
            f"SUMO's --scale {scale:g} scales the learners too: SUMO inserts {scale:g} per "
            "learning vehicle the route files define (summary: learners)"
        )
        extra["warnings"] = [*extra.get("warnings", ()), note]
        print(f"bridge run: warning: {note}", file=sys.stderr)
    return extra


def sumo_coupling(run: SumoRun, resume: dict | None, out: Path, trace, o: RunOptions) -> Coupling:
    """SUMO started on the scenario (or stepped on to the checkpoint and the learners put
    back) and the loop around it; SUMO is closed again if anything fails."""
    config = run.config
    backend = None
    try:
        backend = host = SumoBackend(
            run,
            out,
            max(1, config.output.trace_every // run.substeps),  # FCD: every K SUMO steps
            list(o.sumo_args),
            gui=o.gui,
            fcd_begin=None if resume is None else resume["time"],
        )
        backend = substep_backend(host, run)
        show = backend.show_destinations if o.gui else None
        assign = run.assign(backend.type_of)
        uses = tuple(dict.fromkeys((run.policy_of_type or {}).values()))
        common = {"trace": trace, "on_destinations": show, "assign": assign, "uses": uses}
        if resume is None:
            coupling = Coupling(backend, config, initial=run.initial, evaluate=o.evaluate, **common)
        else:
            arr = resume["arrays"]
            saved = resume["meta"].get("backend", {})
            backend.resume_at(
                resume["time"],
                arr["ids"],
                arr["r"],
                arr["v"],
                arr["heading"],
                resume["pending"],
                saved.get("parked"),
                saved.get("learner_losses"),
                substep=int(saved.get("substep", 0)),
                host_time=saved.get("host_time"),
            )
            state = checkpoint.restored_state(arr, resume["meta"], config)
            coupling = Coupling(backend, config, state=state, **common)
        backend.watch(lambda: coupling.metrics.collisions)
        return coupling
    except BaseException:
        if backend is not None:
            backend.close()
        raise


def substep_backend(host: SumoBackend, run: SumoRun) -> SubstepBackend:
    """The SUMO backend behind :class:`~bridge.sim.substeps.SubstepBackend`, ``run.substeps``
    model steps per SUMO step (1: the host itself, bit for bit)."""
    metres = run.scale.metres
    size = {t.id: (t.length / metres, t.width / metres) for t in run.scenario.learners}

    def size_of(ids):
        rows = np.array([size[t] for t in host.type_of(ids)], dtype=np.float64).reshape(-1, 2)
        return rows[:, 0].copy(), rows[:, 1].copy()

    record = {"substeps_auto": run.substeps_auto, "trace_substeps": run.trace_substeps}
    return SubstepBackend(
        host, run.substeps, run.scenario.step_length, run.config.model.eps, size_of,
        run.scale.speed, record,
    )  # fmt: skip


def load_sumo_checkpoint(path: Path, o: RunOptions) -> dict:
    """A ``bridge run`` checkpoint: arrays, meta, config, step, SUMO time, pending ids."""
    if o.sets:
        raise ConfigError(
            "--set cannot change a resumed run (it keeps the checkpoint's configuration)"
        )
    arrays, meta, saved = load_checkpoint(path)
    return {
        "arrays": arrays,
        "meta": meta,
        "config": saved,
        "step": int(arrays["step"]),
        "time": float(meta["time"]),
        "pending": list(meta.get("pending", [])),
    }
