<?xml version="1.0" encoding="UTF-8"?>
<!-- The paper's world as in polygon.add.xml: one model length unit = maxSpeed x step-length
     = 0.2 m/s x 0.1 s = 0.02 m, the 5.2 m x 2.8 m car is 260 x 140 units and the 100 m
     square is 5000 units, so the preset's 5000 x 5000 world maps 1:1. The vehicles'
     bridge.start, heading and goals (the route file) fix the first spawn;
     later destinations are drawn in the driving polygon from the seed, as in any run. -->
<additional>
    <vType id="autonomous" length="5.2" width="2.8" minGap="2.5" maxSpeed="0.2"
           color="0,160,255" guiShape="passenger">
        <param key="bridge.lambda1" value="1e6"/>
        <param key="bridge.lambda2" value="1e6"/>
        <param key="bridge.eta" value="0.5"/>
        <param key="bridge.recurrence" value="elman"/>
        <param key="bridge.order" value="1"/>
        <param key="bridge.arrival_radius" value="130"/>
    </vType>
    <poly id="driving" type="bridge.driving" color="200,200,200" fill="false" layer="-1"
          shape="0,0 100,0 100,100 0,100"/>
</additional>
