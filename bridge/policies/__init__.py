"""What decides a driven body's next velocity: the policies, peers behind one protocol.

:mod:`~bridge.policies.base` defines the protocol (a policy's input and output arrays) and
the baselines' shared kinematics; :mod:`~bridge.policies.registry` names every policy and
its parameters, each entry a ``"module:Class"`` string imported only when a run builds it.
The policies: ``learned`` (the paper's model), ``straight``, ``orca`` (pyrvo) and the
JuPedSim models (:mod:`~bridge.policies.pedestrian`); none imports another.
"""
