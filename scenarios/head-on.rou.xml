<?xml version="1.0" encoding="UTF-8"?>
<!-- 2 learning vehicles of the encounter preset 'head-on' (bridge.presets), each with
     its own layout in model units (1 unit = 0.02 m here): bridge.start, bridge.heading,
     bridge.goals and bridge.on_arrival (redraw: then a new destination drawn in the polygon
     from the seed, as the paper). They depart at t = 0 on the depot lane; the bridge moves
     them to their starts one step later, in file order (the kinematic world's ids 0..1).
     The preset's trajectories in SUMO (bridge run) and in the standalone world (bridge
     kinematic with the scenario option). -->
<routes>
    <route id="depot" edges="depot"/>
    <vehicle id="0" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free">
        <param key="bridge.start" value="1900.0,2500.0"/>
        <param key="bridge.heading" value="1.0,0.0"/>
        <param key="bridge.goals" value="4000.0,2500.0"/>
        <param key="bridge.on_arrival" value="redraw"/>
    </vehicle>
    <vehicle id="1" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free">
        <param key="bridge.start" value="3100.0,2500.0"/>
        <param key="bridge.heading" value="-1.0,0.0"/>
        <param key="bridge.goals" value="1000.0,2500.0"/>
        <param key="bridge.on_arrival" value="redraw"/>
    </vehicle>
</routes>
