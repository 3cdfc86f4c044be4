<?xml version="1.0" encoding="UTF-8"?>
<!-- 50 learners (as in polygon.rou.xml) and SUMO-driven cars on the road along y = 50 m:
     five per direction already on the road at t = 0, then one per direction every 100 s.
     Sorted by depart. -->
<routes>
    <route id="depot" edges="depot"/>
    <route id="eastward" edges="road_east"/>
    <route id="westward" edges="road_west"/>
    <vehicle id="car_east.0" type="car" route="eastward" depart="0" departPos="10" departSpeed="max"/>
    <vehicle id="car_west.0" type="car" route="westward" depart="0" departPos="30" departSpeed="max"/>
    <vehicle id="car_east.1" type="car" route="eastward" depart="0" departPos="50" departSpeed="max"/>
    <vehicle id="car_west.1" type="car" route="westward" depart="0" departPos="70" departSpeed="max"/>
    <vehicle id="car_east.2" type="car" route="eastward" depart="0" departPos="90" departSpeed="max"/>
    <vehicle id="car_west.2" type="car" route="westward" depart="0" departPos="110" departSpeed="max"/>
    <vehicle id="car_east.3" type="car" route="eastward" depart="0" departPos="130" departSpeed="max"/>
    <vehicle id="car_west.3" type="car" route="westward" depart="0" departPos="150" departSpeed="max"/>
    <vehicle id="car_east.4" type="car" route="eastward" depart="0" departPos="170" departSpeed="max"/>
    <vehicle id="car_west.4" type="car" route="westward" depart="0" departPos="190" departSpeed="max"/>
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
    <flow id="east" type="car" route="eastward" begin="100" period="100" departSpeed="max"/>
    <flow id="west" type="car" route="westward" begin="100" period="100" departSpeed="max"/>
</routes>
