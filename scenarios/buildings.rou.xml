<?xml version="1.0" encoding="UTF-8"?>
<!-- 10 learners on the plaza from t = 0 (the bridge departs them on its hidden depot;
     their route here is replaced); persons walk the footpaths across the plaza, each way:
     12 already on it at t = 0, then one every 8 s from each of its four ends. Sorted by
     depart. -->
<routes>
    <route id="service" edges="service"/>
    <vehicle id="0" type="plaza_car" route="service" depart="0"/>
    <vehicle id="1" type="plaza_car" route="service" depart="0"/>
    <vehicle id="2" type="plaza_car" route="service" depart="0"/>
    <vehicle id="3" type="plaza_car" route="service" depart="0"/>
    <vehicle id="4" type="plaza_car" route="service" depart="0"/>
    <vehicle id="5" type="plaza_car" route="service" depart="0"/>
    <vehicle id="6" type="plaza_car" route="service" depart="0"/>
    <vehicle id="7" type="plaza_car" route="service" depart="0"/>
    <vehicle id="8" type="plaza_car" route="service" depart="0"/>
    <vehicle id="9" type="plaza_car" route="service" depart="0"/>
    <person id="on_east.0" type="walker" depart="0" departPos="10">
        <walk edges="path_west path_east"/>
    </person>
    <person id="on_east.1" type="walker" depart="0" departPos="25">
        <walk edges="path_west path_east"/>
    </person>
    <person id="on_east.2" type="walker" depart="0" departPos="40">
        <walk edges="path_west path_east"/>
    </person>
    <person id="on_west.0" type="walker" depart="0" departPos="10">
        <walk edges="path_east path_west"/>
    </person>
    <person id="on_west.1" type="walker" depart="0" departPos="25">
        <walk edges="path_east path_west"/>
    </person>
    <person id="on_west.2" type="walker" depart="0" departPos="40">
        <walk edges="path_east path_west"/>
    </person>
    <person id="on_north.0" type="walker" depart="0" departPos="10">
        <walk edges="path_south path_north"/>
    </person>
    <person id="on_north.1" type="walker" depart="0" departPos="25">
        <walk edges="path_south path_north"/>
    </person>
    <person id="on_north.2" type="walker" depart="0" departPos="40">
        <walk edges="path_south path_north"/>
    </person>
    <person id="on_south.0" type="walker" depart="0" departPos="10">
        <walk edges="path_north path_south"/>
    </person>
    <person id="on_south.1" type="walker" depart="0" departPos="25">
        <walk edges="path_north path_south"/>
    </person>
    <person id="on_south.2" type="walker" depart="0" departPos="40">
        <walk edges="path_north path_south"/>
    </person>
    <personFlow id="walk_east" type="walker" begin="0" end="3600" period="8">
        <walk edges="path_west path_east"/>
    </personFlow>
    <personFlow id="walk_west" type="walker" begin="2" end="3600" period="8">
        <walk edges="path_east path_west"/>
    </personFlow>
    <personFlow id="walk_north" type="walker" begin="4" end="3600" period="8">
        <walk edges="path_south path_north"/>
    </personFlow>
    <personFlow id="walk_south" type="walker" begin="6" end="3600" period="8">
        <walk edges="path_north path_south"/>
    </personFlow>
</routes>
