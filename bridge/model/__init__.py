"""The model of bridge/model/MODEL.md as pure functions of stacked arrays.

Two implementations of every equation: the torch reference, differentiated by autograd and
kept as the test oracle (:mod:`~bridge.model.invariants`, :mod:`~bridge.model.network`,
:mod:`~bridge.model.kinematics`, :mod:`~bridge.model.learner`), and its compiled mirror
(:mod:`~bridge.model.equations`, :mod:`~bridge.model.kernels`, the opt-in cut-off
:mod:`~bridge.model.neighbours`), each function naming the reference it mirrors. Beside
them: the stacked per-particle state (:mod:`~bridge.model.population`), what a run
measures (:mod:`~bridge.model.metrics`, :mod:`~bridge.model.contacts`) and the
ahead-of-time build (:mod:`~bridge.model.build`). Knows no policy, backend or file format.
"""
