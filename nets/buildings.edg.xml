<?xml version="1.0" encoding="UTF-8"?>
<!-- Footpaths 3 m wide, centred on their axes (pedestrians walk them either way); a
     30 km/h service road. -->
<edges>
    <edge id="path_west" from="west" to="centre" numLanes="1" speed="5.0" width="3.0"
          allow="pedestrian" spreadType="center"/>
    <edge id="path_east" from="centre" to="east" numLanes="1" speed="5.0" width="3.0"
          allow="pedestrian" spreadType="center"/>
    <edge id="path_south" from="south" to="centre" numLanes="1" speed="5.0" width="3.0"
          allow="pedestrian" spreadType="center"/>
    <edge id="path_north" from="centre" to="north" numLanes="1" speed="5.0" width="3.0"
          allow="pedestrian" spreadType="center"/>
    <edge id="service" from="service_west" to="service_east" numLanes="1" speed="8.33"
          disallow="pedestrian" spreadType="center"/>
</edges>
