<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-14T22:33:08.939511+00:00 by Eclipse SUMO netconvert 1.28.0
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

    <location netOffset="0.00,0.00" convBoundary="-5000.00,-1000.00,5000.00,-1000.00" origBoundary="-5000.00,-1000.00,5000.00,-1000.00" projParameter="!"/>

    <edge id="depot" from="depot_start" to="depot_end" priority="-1">
        <lane id="depot_0" index="0" speed="13.89" length="10000.00" shape="-5000.00,-1001.60 5000.00,-1001.60"/>
    </edge>

    <junction id="depot_end" type="dead_end" x="5000.00" y="-1000.00" incLanes="depot_0" intLanes="" shape="5000.00,-1003.20 5000.00,-1000.00"/>
    <junction id="depot_start" type="dead_end" x="-5000.00" y="-1000.00" incLanes="" intLanes="" shape="-5000.00,-1000.00 -5000.00,-1003.20"/>

</net>
