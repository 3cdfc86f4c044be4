<?xml version="1.0" encoding="UTF-8"?>
<!-- 1 learning vehicle departing at t = 0 on the depot lane; the bridge moves them to the
     preset's positions one step later. The order of departure is the preset's car order
     (the kinematic world's ids 0..0). -->
<routes>
    <route id="depot" edges="depot"/>
    <vehicle id="0" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
</routes>
