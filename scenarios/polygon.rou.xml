<?xml version="1.0" encoding="UTF-8"?>
<!-- 50 learning vehicles, all departing at t = 0 on the depot lane (sorted by depart,
     departSpeed 0, free positions); the bridge moves them to their spawn one step later.
     The order of departure is the order of the kinematic world's ids 0..49. -->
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
    <vehicle id="10" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="11" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="12" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="13" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="14" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="15" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="16" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="17" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="18" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="19" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="20" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="21" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="22" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="23" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="24" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="25" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="26" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="27" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="28" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="29" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="30" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="31" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="32" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="33" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="34" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="35" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="36" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="37" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="38" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="39" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="40" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="41" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="42" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="43" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="44" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="45" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="46" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="47" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="48" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="49" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
</routes>
