<?xml version="1.0" encoding="UTF-8"?>
<!-- The road-speeds scenario: a two-way street along y = 0 with sidewalks, and a footpath
     along y = 70 m; the plaza between them (scenarios/road-speeds.add.xml) is off-road.
     Build: netconvert -c nets/road-speeds.netccfg -->
<nodes>
    <node id="west" x="-200.0" y="0.0"/>
    <node id="east" x="300.0" y="0.0"/>
    <node id="path_west" x="-200.0" y="70.0"/>
    <node id="path_east" x="300.0" y="70.0"/>
</nodes>
