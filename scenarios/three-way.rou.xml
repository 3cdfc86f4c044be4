<?xml version="1.0" encoding="UTF-8"?>
<!-- 3 learning vehicles of the encounter preset 'three-way' (bridge.presets), each with
     its own layout in model units (1 unit = 0.02 m here): bridge.start, bridge.heading,
     bridge.goals and bridge.on_arrival (redraw: then a new destination drawn in the polygon
     from the seed, as the paper). They depart at t = 0 on the depot lane; the bridge moves
     them to their starts one step later, in file order (the kinematic world's ids 0..2).
     The preset's trajectories in SUMO (bridge run) and in the standalone world (bridge
     kinematic with the scenario option). -->
<routes>
    <route id="depot" edges="depot"/>
    <vehicle id="0" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free">
        <param key="bridge.start" value="2500.0,3200.0"/>
        <param key="bridge.heading" value="-6.123233995736766e-17,-1.0"/>
        <param key="bridge.goals" value="2500.0,1800.0"/>
        <param key="bridge.on_arrival" value="redraw"/>
    </vehicle>
    <vehicle id="1" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free">
        <param key="bridge.start" value="1893.782217350893,2150.0"/>
        <param key="bridge.heading" value="0.8660254037844386,0.5000000000000001"/>
        <param key="bridge.goals" value="3106.217782649107,2850.0"/>
        <param key="bridge.on_arrival" value="redraw"/>
    </vehicle>
    <vehicle id="2" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free">
        <param key="bridge.start" value="3106.217782649107,2149.9999999999995"/>
        <param key="bridge.heading" value="-0.8660254037844384,0.5000000000000004"/>
        <param key="bridge.goals" value="1893.782217350893,2850.0000000000005"/>
        <param key="bridge.on_arrival" value="redraw"/>
    </vehicle>
</routes>
