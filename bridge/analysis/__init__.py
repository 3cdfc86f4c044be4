"""Reading what runs wrote, in pandas and in pictures.

Run folders and SUMO's floating-car data of any form become one states table; from it,
encounters of pairs, collisions, passing sides and the traffic-rule tests, the metrics
table and the paper's figures. Everything here reads files and arrays: nothing steps a
simulation, so the same analysis serves both backends and other people's SUMO outputs.
"""
