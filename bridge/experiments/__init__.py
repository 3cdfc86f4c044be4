"""Everything that runs many runs or one command: the flag vocabulary and command bodies
shared by the command line and the sweeps, the sweep specification and its engine on Ray,
the comparison of policies, the reproduction of the paper's setting, the study and the
benchmarks. The command line (:mod:`bridge.cli`) only parses and dispatches to these.
"""
