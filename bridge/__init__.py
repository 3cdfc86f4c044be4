"""bridge: learned autonomous particles (arXiv:2301.10077), standalone and in Eclipse SUMO.

Notebook entry points: :func:`kinematic_world` builds the standalone world as a
:class:`Coupling`; its :meth:`Coupling.step` returns a :class:`StepRecord` of arrays.
"""

__version__ = "0.1.0"

from bridge.config import (  # noqa: E402
    ConfigError,
    ModelConfig,
    OutputConfig,
    PolicyConfig,
    RunConfig,
    WorldConfig,
)
from bridge.coupling import Coupling, ModelDiverged, StepRecord, kinematic_world  # noqa: E402
from bridge.layout import Layout  # noqa: E402

__all__ = [
    "ConfigError",
    "Coupling",
    "Layout",
    "ModelConfig",
    "ModelDiverged",
    "OutputConfig",
    "PolicyConfig",
    "RunConfig",
    "StepRecord",
    "WorldConfig",
    "kinematic_world",
]
