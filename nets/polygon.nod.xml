<?xml version="1.0" encoding="UTF-8"?>
<!-- The depot of the polygon and plaza scenarios: both ends of one long edge, 1 km south
     of the driving area, so that no free-moving vehicle is ever captured onto its lane.
     Learning vehicles depart here and are moved into the area one step later.
     Build: netconvert -c nets/polygon.netccfg -->
<nodes>
    <node id="depot_start" x="-5000.0" y="-1000.0"/>
    <node id="depot_end" x="5000.0" y="-1000.0"/>
    <!-- the far end of the frame edge: the net's boundary then spans every driving
         polygon of the scenarios (-5 km..5 km, -1 km..1.1 km), which the bridge checks -->
    <node id="frame_end" x="5000.0" y="1100.0"/>
</nodes>
