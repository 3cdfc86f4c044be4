<?xml version="1.0" encoding="UTF-8"?>
<!-- The road's speed limit is the learners' own maxSpeed x 2 (0.4 m/s), so that the
     cars cross the area in about 2,500 steps and the learners can react to them. -->
<edges>
    <edge id="depot" from="depot_start" to="depot_end" numLanes="1" speed="13.89"/>
    <edge id="frame" from="depot_end" to="frame_end" numLanes="1" speed="13.89"/>
    <edge id="road_east" from="west" to="east" numLanes="1" speed="0.4"/>
    <edge id="road_west" from="east" to="west" numLanes="1" speed="0.4"/>
</edges>
