<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-15T19:45:22.728046+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="polygon.nod.xml"/>
        <edge-files value="polygon.edg.xml"/>
    </input>

    <output>
        <output-file value="polygon.net.xml"/>
    </output>

    <processing>
        <offset.disable-normalization value="true"/>
    </processing>

</netconvertConfiguration>
-->

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.00,0.00" convBoundary="-5000.00,-1000.00,5000.00,1100.00" origBoundary="-5000.00,-1000.00,5000.00,1100.00" projParameter="!"/>

    <edge id=":depot_end_0" function="internal">
        <lane id=":depot_end_0_0" index="0" speed="3.90" length="2.58" shape="5000.00,-1001.60 5000.70,-1001.50 5001.20,-1001.20 5001.50,-1000.70 5001.60,-1000.00"/>
    </edge>

    <edge id="depot" from="depot_start" to="depot_end" priority="-1">
        <lane id="depot_0" index="0" speed="13.89" length="10000.00" shape="-5000.00,-1001.60 5000.00,-1001.60"/>
    </edge>
    <edge id="frame" from="depot_end" to="frame_end" priority="-1">
        <lane id="frame_0" index="0" speed="13.89" length="2100.00" shape="5001.60,-1000.00 5001.60,1100.00"/>
    </edge>

    <junction id="depot_end" type="priority" x="5000.00" y="-1000.00" incLanes="depot_0" intLanes=":depot_end_0_0" shape="5000.00,-1000.00 5003.20,-1000.00 5002.84,-1001.78 5002.40,-1002.40 5001.78,-1002.84 5000.98,-1003.11 5000.00,-1003.20">
        <request index="0" response="0" foes="0" cont="0"/>
    </junction>
    <junction id="depot_start" type="dead_end" x="-5000.00" y="-1000.00" incLanes="" intLanes="" shape="-5000.00,-1000.00 -5000.00,-1003.20"/>
    <junction id="frame_end" type="dead_end" x="5000.00" y="1100.00" incLanes="frame_0" intLanes="" shape="5003.20,1100.00 5000.00,1100.00"/>

    <connection from="depot" to="frame" fromLane="0" toLane="0" via=":depot_end_0_0" dir="l" state="M"/>

    <connection from=":depot_end_0" to="frame" fromLane="0" toLane="0" dir="l" state="M"/>

</net>
