<?xml version="1.0" encoding="UTF-8"?>
<!-- mixed: learners, ORCA cars and SUMO-driven cars. The polygon world plus a road along y = 50 m (nets/crossing.*). The paper's units (MODEL.md): one model length unit = maxSpeed x step-length
     = 0.2 m/s x 0.1 s = 0.02 m, so the 5.2 m x 2.8 m car is 260 x 140 units and the
     100 m square is 5000 units. Every bridge.* value is in model units. -->
<additional>
    <!-- the SUMO-driven cars on the road: same size as the learners, sensed, not learning -->
    <vType id="car" vClass="passenger" length="5.2" width="2.8" minGap="2.5" maxSpeed="0.4"
           color="255,60,0"/>
    <vType id="autonomous" length="5.2" width="2.8" minGap="2.5" maxSpeed="0.2"
           color="0,160,255" guiShape="passenger">
        <param key="bridge.lambda1" value="1e6"/>
        <param key="bridge.lambda2" value="1e6"/>
        <param key="bridge.eta" value="0.5"/>
        <param key="bridge.recurrence" value="elman"/>
        <param key="bridge.order" value="1"/>
        <param key="bridge.arrival_radius" value="130"/>
    </vType>
    <!-- the same model section (one model per run); only the policy differs -->
    <vType id="orca_car" length="5.2" width="2.8" minGap="2.5" maxSpeed="0.2"
           color="0,200,80" guiShape="passenger">
        <param key="bridge.policy" value="orca"/>
        <param key="bridge.orca.time_horizon" value="100"/>
        <param key="bridge.lambda1" value="1e6"/>
        <param key="bridge.lambda2" value="1e6"/>
        <param key="bridge.eta" value="0.5"/>
        <param key="bridge.recurrence" value="elman"/>
        <param key="bridge.order" value="1"/>
        <param key="bridge.arrival_radius" value="130"/>
    </vType>
    <!-- Spawns and destinations are drawn uniformly inside this polygon (any simple
         polygon works); it does not confine the cars. -->
    <poly id="driving" type="bridge.driving" color="200,200,200" fill="false" layer="-1"
          shape="0,0 100,0 100,100 0,100"/>
</additional>
