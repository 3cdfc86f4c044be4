<?xml version="1.0" encoding="UTF-8"?>
<!-- The crossing scenario: the polygon net's depot plus a two-way road along y = 50 m
     that crosses the 100 m x 100 m driving area from west to east.
     Build: netconvert -c nets/crossing.netccfg -->
<nodes>
    <node id="depot_start" x="-5000.0" y="-1000.0"/>
    <node id="depot_end" x="5000.0" y="-1000.0"/>
    <!-- the far end of the frame edge: the net's boundary then spans every driving
         polygon of the scenarios (-5 km..5 km, -1 km..1.1 km), which the bridge checks -->
    <node id="frame_end" x="5000.0" y="1100.0"/>
    <node id="west" x="-50.0" y="50.0"/>
    <node id="east" x="150.0" y="50.0"/>
</nodes>
