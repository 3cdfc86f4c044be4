"""The standalone world of bridge/model/MODEL.md as a ready :class:`~bridge.sim.coupling.Coupling`:
a fresh run, or one resumed from a checkpoint (the notebook entry points)."""

from __future__ import annotations

from pathlib import Path

from bridge.core.config import RunConfig
from bridge.sim.backend import Bodies, KinematicBackend
from bridge.sim.checkpoint import load_state, restored_state
from bridge.sim.coupling import Coupling
from bridge.sim.layout import Layout
from bridge.sim.recording import TraceWriter


def kinematic_ids(n: int) -> list[str]:
    return [str(i) for i in range(n)]


def kinematic_world(
    config: RunConfig,
    trace: TraceWriter | None = None,
    fcd=None,
    sensed: Bodies | None = None,
    initial: Layout | None = None,
    evaluate: bool = False,
    departures=None,
) -> Coupling:
    """The standalone world of MODEL.md as a ready :class:`Coupling` (notebook entry point).

    Args:
        config: the run configuration (``config.world.n`` particles, ``config.seed``).
        trace: optional trace writer; fcd: optional FCD writer.
        sensed: optional scripted bodies moving at constant velocity.
        initial: optional deterministic first placement (see :class:`~bridge.sim.layout.Layout`).
        evaluate: also accumulate the comparison metrics (:mod:`bridge.sim.evaluation`).
        departures: optional, who enters when and stays how long (a scenario's learners,
            :class:`bridge.sim.departures.Departures`); default ids ``0..n-1`` at step 0.
    """
    w = config.world
    ids = kinematic_ids(w.n) if departures is None else []
    backend = KinematicBackend(
        ids,
        w.car_length,
        w.car_width,
        config.model.eps,
        sensed=sensed,
        fcd=fcd,
        departures=departures,
    )
    return Coupling(backend, config, trace=trace, initial=initial, evaluate=evaluate)


def resume_kinematic(path: Path, config: RunConfig, trace=None, fcd=None) -> Coupling:
    """Continue a standalone run from a checkpoint (bit-identical to the unbroken run)."""
    arrays, meta, _ = load_state(path)
    state = restored_state(arrays, meta, config)
    w = config.world
    backend = KinematicBackend(
        [], w.car_length, w.car_width, config.model.eps, fcd=fcd, frame=state["step"]
    )
    backend.restore([str(i) for i in arrays["ids"]], arrays["r"], arrays["v"], arrays["heading"])
    backend.add(list(meta.get("pending", [])))
    backend.restore_state(meta.get("backend", {}))
    return Coupling(backend, config, trace=trace, state=state)
