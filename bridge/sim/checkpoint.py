"""Reading a checkpoint back: the arrays and meta a :class:`~bridge.sim.coupling.Coupling`
wrote (``Coupling.checkpoint``), and the state its constructor takes to continue
bit-identically."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bridge.core.config import RunConfig
from bridge.model.metrics import RunMetrics
from bridge.model.population import Population
from bridge.sim.recording import load_checkpoint

#: the layout of ``checkpoint-<step>.npz`` this code writes and reads
CHECKPOINT_VERSION = 1


def load_state(path: Path) -> tuple[dict, dict, RunConfig]:
    """Read a checkpoint: ``(arrays, meta, config)``; raises OSError, ValueError, KeyError."""
    arrays, meta = load_checkpoint(path)
    if meta.get("version") != CHECKPOINT_VERSION:
        raise ValueError(f"unsupported checkpoint version {meta.get('version')!r}")
    return arrays, meta, RunConfig.from_dict(meta["config"])


def restored_state(arrays: dict, meta: dict, config: RunConfig) -> dict:
    """The ``state`` argument of the constructor, from a loaded checkpoint."""
    np_dtype = np.float64 if config.model.dtype == "float64" else np.float32
    ids = [str(i) for i in arrays["ids"]]
    pop = Population.empty(max(len(ids), 1), np_dtype).add(
        ids, arrays["W"], arrays["b"], arrays["dest"], 0
    )
    k = pop.slots_of(ids)  # add() made fresh arrays: fill the rest of the state in place
    pop.h[k], pop.dest_step[k] = arrays["h"], arrays["dest_step"]
    rng_world, rng_net = np.random.default_rng(), np.random.default_rng()
    rng_world.bit_generator.state = meta["rng_world"]
    rng_net.bit_generator.state = meta["rng_net"]
    return {
        "population": pop,
        "metrics": RunMetrics.from_state(meta["metrics"]),
        "rng_world": rng_world,
        "rng_net": rng_net,
        "step": int(arrays["step"]),
        "policy_of": meta.get("policy_of", {}),
        "routes": meta.get("routes", {}),
        "corners": meta.get("corners", {}),
        "walls": meta.get("walls"),
        "evaluation": meta.get("evaluation"),
        "layout": meta.get("layout"),
        "divergence": meta.get("divergence"),
        "saturations": meta.get("saturations", []),
    }
