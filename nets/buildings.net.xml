<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-24T08:33:53.885765+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="buildings.nod.xml"/>
        <edge-files value="buildings.edg.xml"/>
    </input>

    <output>
        <output-file value="buildings.net.xml"/>
    </output>

    <processing>
        <offset.disable-normalization value="true"/>
    </processing>

    <pedestrian>
        <walkingareas value="true"/>
    </pedestrian>

</netconvertConfiguration>
-->

<net version="1.20" junctionCornerDetail="5" walkingareas="true" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.00,0.00" convBoundary="-10.00,-20.00,110.00,90.00" origBoundary="-10.00,-20.00,110.00,90.00" projParameter="!"/>

    <edge id=":centre_w0" function="walkingarea">
        <lane id=":centre_w0_0" index="0" allow="pedestrian" speed="2.78" length="4.83" width="3.00" shape="48.50,43.00 51.50,43.00 51.67,42.17 51.87,41.88 52.17,41.67 52.54,41.54 53.00,41.50 53.00,38.50 52.17,38.33 51.88,38.12 51.67,37.83 51.54,37.46 51.50,37.00 48.50,37.00 48.33,37.83 48.13,38.12 47.83,38.33 47.46,38.46 47.00,38.50 47.00,41.50 47.83,41.67 48.12,41.88 48.33,42.17 48.46,42.54"/>
    </edge>
    <edge id="path_east" from="centre" to="east" priority="-1" spreadType="center">
        <lane id="path_east_0" index="0" allow="pedestrian" speed="5.00" length="57.00" width="3.00" shape="53.00,40.00 110.00,40.00"/>
    </edge>
    <edge id="path_north" from="centre" to="north" priority="-1" spreadType="center">
        <lane id="path_north_0" index="0" allow="pedestrian" speed="5.00" length="47.00" width="3.00" shape="50.00,43.00 50.00,90.00"/>
    </edge>
    <edge id="path_south" from="south" to="centre" priority="-1" spreadType="center">
        <lane id="path_south_0" index="0" allow="pedestrian" speed="5.00" length="47.00" width="3.00" shape="50.00,-10.00 50.00,37.00"/>
    </edge>
    <edge id="path_west" from="west" to="centre" priority="-1" spreadType="center">
        <lane id="path_west_0" index="0" allow="pedestrian" speed="5.00" length="57.00" width="3.00" shape="-10.00,40.00 47.00,40.00"/>
    </edge>
    <edge id="service" from="service_west" to="service_east" priority="-1" spreadType="center">
        <lane id="service_0" index="0" disallow="pedestrian" speed="8.33" length="120.00" shape="-10.00,-20.00 110.00,-20.00"/>
    </edge>

    <junction id="centre" type="dead_end" x="50.00" y="40.00" incLanes="path_south_0 path_west_0" intLanes="" shape="48.50,43.00 51.50,43.00 51.67,42.17 51.87,41.88 52.17,41.67 52.54,41.54 53.00,41.50 53.00,38.50 52.17,38.33 51.88,38.12 51.67,37.83 51.54,37.46 51.50,37.00 48.50,37.00 48.33,37.83 48.13,38.12 47.83,38.33 47.46,38.46 47.00,38.50 47.00,41.50 47.83,41.67 48.12,41.88 48.33,42.17 48.46,42.54"/>
    <junction id="east" type="dead_end" x="110.00" y="40.00" incLanes="path_east_0" intLanes="" shape="110.00,38.50 110.00,41.50"/>
    <junction id="north" type="dead_end" x="50.00" y="90.00" incLanes="path_north_0" intLanes="" shape="51.50,90.00 48.50,90.00"/>
    <junction id="service_east" type="dead_end" x="110.00" y="-20.00" incLanes="service_0" intLanes="" shape="110.00,-21.60 110.00,-18.40"/>
    <junction id="service_west" type="dead_end" x="-10.00" y="-20.00" incLanes="" intLanes="" shape="-10.00,-18.40 -10.00,-21.60"/>
    <junction id="south" type="dead_end" x="50.00" y="-10.00" incLanes="" intLanes="" shape="48.50,-10.00 51.50,-10.00"/>
    <junction id="west" type="dead_end" x="-10.00" y="40.00" incLanes="" intLanes="" shape="-10.00,41.50 -10.00,38.50"/>

    <connection from=":centre_w0" to="path_north" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":centre_w0" to="path_east" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from="path_south" to=":centre_w0" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from="path_west" to=":centre_w0" fromLane="0" toLane="0" dir="s" state="M"/>
</net>
