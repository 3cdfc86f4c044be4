"""bridge: learned autonomous particles (arXiv:2301.10077), standalone and in Eclipse SUMO.

Notebook entry points: :func:`kinematic_world` builds the standalone world as a
:class:`Coupling`; its :meth:`Coupling.step` returns a :class:`StepRecord` of arrays.
A :class:`Layout` gives the bodies' starts, headings, goal lists and on-arrival behaviour
(:data:`ON_ARRIVAL`); :func:`load_scenario` and :func:`resolve_scenario` read a SUMO
scenario (its per-vehicle layouts: :func:`scenario_layout`) into a run configuration for
either backend.
"""

from bridge.core.config import (
    VERSION,
    ModelConfig,
    OutputConfig,
    PolicyConfig,
    RunConfig,
    WorldConfig,
)
from bridge.core.errors import ConfigError, ModelDiverged
from bridge.sim.coupling import Coupling, StepRecord
from bridge.sim.layout import ON_ARRIVAL, Layout
from bridge.sim.standalone import kinematic_world
from bridge.sumo.scenario import load_scenario, scenario_layout
from bridge.sumo.scenario import resolve as resolve_scenario

__version__ = VERSION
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
