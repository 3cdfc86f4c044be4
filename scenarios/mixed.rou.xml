<?xml version="1.0" encoding="UTF-8"?>
<!-- 20 bridge-driven cars: even ids learn (the paper's model), odd ids are driven by ORCA
     (vType orca_car, bridge.policy = orca); SUMO-driven cars on the road along y = 50 m
     as in crossing.rou.xml. Sorted by depart. -->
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
    <vehicle id="1" type="orca_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="2" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="3" type="orca_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="4" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="5" type="orca_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="6" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="7" type="orca_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="8" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="9" type="orca_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="10" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="11" type="orca_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="12" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="13" type="orca_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="14" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="15" type="orca_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="16" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="17" type="orca_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="18" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="19" type="orca_car" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <flow id="east" type="car" route="eastward" begin="100" period="100" departSpeed="max"/>
    <flow id="west" type="car" route="westward" begin="100" period="100" departSpeed="max"/>
</routes>
