<?xml version="1.0" encoding="UTF-8"?>
<!-- 10 learning vehicles departing at t = 0 on the depot lane; the bridge moves them to the
     benchmark's positions one step later, in the order of departure (ids 0..9). -->
<routes>
    <route id="depot" edges="depot"/>
    <vehicle id="0" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="1" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="2" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="3" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="4" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="5" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="6" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="7" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="8" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="9" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
</routes>
