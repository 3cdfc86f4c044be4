"""The loop and what it owns: one object reads the world, asks the policies, writes back
and keeps the books.

:mod:`~bridge.sim.coupling` owns the loop over the backend protocol of
:mod:`~bridge.sim.backend` (the standalone kinematic world is one backend, SUMO another);
layouts, departures and the deterministic presets place the bodies; the evaluation,
recording and runner turn a loop into a run with outputs, checkpoints and a clean end;
:mod:`~bridge.sim.settings` is the one ``KEY=VALUE`` grammar. Knows no file format of SUMO.
"""
