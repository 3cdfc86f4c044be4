"""bridge: learned autonomous particles (arXiv:2301.10077), standalone and in Eclipse SUMO.

Notebook entry points: :func:`kinematic_world` builds the standalone world as a
:class:`Coupling`; its :meth:`Coupling.step` returns a :class:`StepRecord` of arrays.
A :class:`Layout` gives the bodies' starts, headings, goal lists and on-arrival behaviour
(:data:`ON_ARRIVAL`); :func:`load_scenario` and :func:`resolve_scenario` read a SUMO
scenario (its per-vehicle layouts: :func:`scenario_layout`) into a run configuration for
either backend.
"""

__version__ = "0.1.0"

from bridge.core.config import (  # noqa: E402
    ConfigError,
    ModelConfig,
    OutputConfig,
    PolicyConfig,
    RunConfig,
    WorldConfig,
)
from bridge.core.errors import ModelDiverged
from bridge.sim.coupling import Coupling, StepRecord, kinematic_world  # noqa: E402
from bridge.sim.layout import ON_ARRIVAL, Layout  # noqa: E402
from bridge.sumo.scenario import load_scenario, scenario_layout  # noqa: E402
from bridge.sumo.scenario import resolve as resolve_scenario  # noqa: E402

__all__ = [
    "ConfigError",
    "Coupling",
    "Layout",
    "ON_ARRIVAL",
    "ModelConfig",
    "ModelDiverged",
    "OutputConfig",
    "PolicyConfig",
    "RunConfig",
    "StepRecord",
    "WorldConfig",
    "kinematic_world",
    "load_scenario",
    "resolve_scenario",
    "scenario_layout",
]
