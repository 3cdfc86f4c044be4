<?xml version="1.0" encoding="UTF-8"?>
<!-- The buildings scenario: two pedestrian-only footpaths crossing the plaza
     (scenarios/buildings.add.xml: 0..100 m x 0..80 m) at its centre (50, 40), each 10 m
     longer than the plaza at both ends; a service road 20 m south of it, the learners'
     nominal route (the bridge departs them on its hidden depot).
     Build: netconvert -c nets/buildings.netccfg -->
<nodes>
    <node id="west" x="-10.0" y="40.0"/>
    <node id="centre" x="50.0" y="40.0"/>
    <node id="east" x="110.0" y="40.0"/>
    <node id="south" x="50.0" y="-10.0"/>
    <node id="north" x="50.0" y="90.0"/>
    <node id="service_west" x="-10.0" y="-20.0"/>
    <node id="service_east" x="110.0" y="-20.0"/>
</nodes>
