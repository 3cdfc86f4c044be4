<?xml version="1.0" encoding="UTF-8"?>
<!-- The paper's units: one model length unit = maxSpeed x step-length = 0.2 m/s x 0.1 s =
     0.02 m, the 5.2 m x 2.8 m car is 260 x 140 units. bridge.preset places the circle; the
     driving polygon is a 120 m square round the paper's 100 m world, so that every circle of
     bridge.benchmarks (radius up to 2500 units, 50 m) lies inside it (arrivals leave). -->
<additional>
    <vType id="autonomous" length="5.2" width="2.8" minGap="2.5" maxSpeed="0.2"
           color="0,160,255" guiShape="passenger">
        <param key="bridge.preset" value="circle-12"/>
        <param key="bridge.lambda1" value="1e6"/>
        <param key="bridge.lambda2" value="1e6"/>
        <param key="bridge.eta" value="0.5"/>
        <param key="bridge.recurrence" value="elman"/>
        <param key="bridge.order" value="1"/>
        <param key="bridge.arrival_radius" value="130"/>
    </vType>
    <poly id="driving" type="bridge.driving" color="200,200,200" fill="false" layer="-1"
          shape="-10,-10 110,-10 110,110 -10,110"/>
</additional>
