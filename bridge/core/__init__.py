"""The ground floor: what every layer shares and nothing above it defines again.

Errors and how the command line reports them (:mod:`~bridge.core.errors`), the frozen
configuration dataclasses (:mod:`~bridge.core.config`), every unit and frame conversion
between the model and SUMO (:mod:`~bridge.core.units`), the driving polygon's geometry
(:mod:`~bridge.core.world`), the named variants of the model (:mod:`~bridge.core.variants`)
and numba on first use with the ahead-of-time build's loader (:mod:`~bridge.core.jit`).
Imports nothing of bridge above it.
"""
