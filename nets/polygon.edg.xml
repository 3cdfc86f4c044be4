<?xml version="1.0" encoding="UTF-8"?>
<!-- 10 km long, so that 1,000+ cars (length + minGap 7.7 m each) depart in one step. -->
<edges>
    <edge id="depot" from="depot_start" to="depot_end" numLanes="1" speed="13.89"/>
    <edge id="frame" from="depot_end" to="frame_end" numLanes="1" speed="13.89"/>
</edges>
