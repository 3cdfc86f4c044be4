<?xml version="1.0" encoding="UTF-8"?>
<!-- A 50 km/h street, one lane per direction, each with a 2 m sidewalk on its outer side
     (the westbound one faces the plaza); a pedestrian-only footpath on the plaza's far side. -->
<edges>
    <edge id="street_east" from="west" to="east" numLanes="1" speed="13.89" sidewalkWidth="2.0"/>
    <edge id="street_west" from="east" to="west" numLanes="1" speed="13.89" sidewalkWidth="2.0"/>
    <edge id="path_east" from="path_west" to="path_east" numLanes="1" speed="5.0" width="3.0"
          allow="pedestrian"/>
    <edge id="path_west" from="path_east" to="path_west" numLanes="1" speed="5.0" width="3.0"
          allow="pedestrian"/>
</edges>
