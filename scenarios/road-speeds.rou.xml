<?xml version="1.0" encoding="UTF-8"?>
<!-- 8 learners on the plaza from t = 0 (the bridge departs them on its hidden depot;
     their route here is replaced); a car every 4 s each way on the street, a pedestrian
     every 6 s each way on the street's sidewalks and on the footpath. Sorted by depart. -->
<routes>
    <route id="eastward" edges="street_east"/>
    <route id="westward" edges="street_west"/>
    <vehicle id="0" type="road_car" route="eastward" depart="0"/>
    <vehicle id="1" type="road_car" route="eastward" depart="0"/>
    <vehicle id="2" type="road_car" route="eastward" depart="0"/>
    <vehicle id="3" type="road_car" route="eastward" depart="0"/>
    <vehicle id="4" type="road_car" route="eastward" depart="0"/>
    <vehicle id="5" type="road_car" route="eastward" depart="0"/>
    <vehicle id="6" type="road_car" route="eastward" depart="0"/>
    <vehicle id="7" type="road_car" route="eastward" depart="0"/>
    <flow id="car_east" type="car" route="eastward" begin="0" end="3600" period="4"
          departSpeed="max" departLane="best"/>
    <personFlow id="walk_east" type="walker" begin="0" end="3600" period="6">
        <walk edges="street_east"/>
    </personFlow>
    <personFlow id="walk_west" type="walker" begin="1" end="3600" period="6">
        <walk edges="street_west"/>
    </personFlow>
    <flow id="car_west" type="car" route="westward" begin="2" end="3600" period="4"
          departSpeed="max" departLane="best"/>
    <personFlow id="path_east" type="walker" begin="2" end="3600" period="6">
        <walk edges="path_east"/>
    </personFlow>
    <personFlow id="path_west" type="walker" begin="3" end="3600" period="6">
        <walk edges="path_west"/>
    </personFlow>
</routes>
