<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-24T06:19:28.707306+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="road-speeds.nod.xml"/>
        <edge-files value="road-speeds.edg.xml"/>
    </input>

    <output>
        <output-file value="road-speeds.net.xml"/>
    </output>

    <processing>
        <offset.disable-normalization value="true"/>
    </processing>

</netconvertConfiguration>
-->

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.00,0.00" convBoundary="-200.00,0.00,300.00,70.00" origBoundary="-200.00,0.00,300.00,70.00" projParameter="!"/>

    <edge id=":east_0" function="internal">
        <lane id=":east_0_0" index="0" disallow="pedestrian" speed="3.65" length="4.67" shape="300.00,-1.60 301.20,-0.80 301.60,0.00 301.20,0.80 300.00,1.60"/>
    </edge>
    <edge id=":west_0" function="internal">
        <lane id=":west_0_0" index="0" disallow="pedestrian" speed="3.65" length="4.67" shape="-200.00,1.60 -201.20,0.80 -201.60,0.00 -201.20,-0.80 -200.00,-1.60"/>
    </edge>

    <edge id="path_east" from="path_west" to="path_east" priority="-1">
        <lane id="path_east_0" index="0" allow="pedestrian" speed="5.00" length="500.00" width="3.00" shape="-200.00,68.50 300.00,68.50"/>
    </edge>
    <edge id="path_west" from="path_east" to="path_west" priority="-1">
        <lane id="path_west_0" index="0" allow="pedestrian" speed="5.00" length="500.00" width="3.00" shape="300.00,71.50 -200.00,71.50"/>
    </edge>
    <edge id="street_east" from="west" to="east" priority="-1">
        <lane id="street_east_0" index="0" allow="pedestrian" speed="13.89" length="500.00" width="2.00" shape="-200.00,-4.20 300.00,-4.20"/>
        <lane id="street_east_1" index="1" disallow="pedestrian" speed="13.89" length="500.00" shape="-200.00,-1.60 300.00,-1.60"/>
    </edge>
    <edge id="street_west" from="east" to="west" priority="-1">
        <lane id="street_west_0" index="0" allow="pedestrian" speed="13.89" length="500.00" width="2.00" shape="300.00,4.20 -200.00,4.20"/>
        <lane id="street_west_1" index="1" disallow="pedestrian" speed="13.89" length="500.00" shape="300.00,1.60 -200.00,1.60"/>
    </edge>

    <junction id="east" type="priority" x="300.00" y="0.00" incLanes="street_east_0 street_east_1" intLanes=":east_0_0" shape="300.00,0.00 300.00,-5.20 300.00,0.00">
        <request index="0" response="0" foes="0" cont="0"/>
    </junction>
    <junction id="path_east" type="dead_end" x="300.00" y="70.00" incLanes="path_east_0" intLanes="" shape="300.00,70.00 300.00,67.00 300.00,70.00"/>
    <junction id="path_west" type="dead_end" x="-200.00" y="70.00" incLanes="path_west_0" intLanes="" shape="-200.00,70.00 -200.00,73.00 -200.00,70.00"/>
    <junction id="west" type="priority" x="-200.00" y="0.00" incLanes="street_west_0 street_west_1" intLanes=":west_0_0" shape="-200.00,0.00 -200.00,5.20 -200.00,0.00">
        <request index="0" response="0" foes="0" cont="0"/>
    </junction>

    <connection from="street_east" to="street_west" fromLane="1" toLane="1" via=":east_0_0" dir="t" state="M"/>
    <connection from="street_west" to="street_east" fromLane="1" toLane="1" via=":west_0_0" dir="t" state="M"/>

    <connection from=":east_0" to="street_west" fromLane="0" toLane="1" dir="t" state="M"/>
    <connection from=":west_0" to="street_east" fromLane="0" toLane="1" dir="t" state="M"/>

</net>
