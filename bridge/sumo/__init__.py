"""Eclipse SUMO as a host: scenario files, their resolution into a run, and the libsumo
backend.

The scenario's files are read without starting SUMO and resolved into a run configuration
for either backend; the hidden depot lets learners depart on any net; the backend is the
only module that imports libsumo (and traci, for ``--gui``). The measured facts about SUMO
1.28 this adapter relies on are in bridge/sumo/SUMO.md.
"""
