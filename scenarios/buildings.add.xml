<?xml version="1.0" encoding="UTF-8"?>
<!-- Realistic units, as scenarios/plaza.add.xml: maxSpeed 10 m/s x step-length 0.1 s = 1 m
     per model unit, so the 5 m x 1.8 m car is 5 x 1.8 units; lambda scales with size^3,
     the paper's stabilised 3e7 x (5/260)^3 -> 213 (log1p inputs, grad_clip 1; see the
     plaza's comment). The arrival radius is half a car length, 2.5 m. -->
<additional>
    <vType id="plaza_car" length="5" width="1.8" minGap="2.5" maxSpeed="10"
           color="0,160,255" guiShape="passenger">
        <param key="bridge.lambda1" value="213"/>
        <param key="bridge.lambda2" value="213"/>
        <param key="bridge.eta" value="0.5"/>
        <param key="bridge.inputs" value="log1p"/>
        <param key="bridge.grad_clip" value="1"/>
        <param key="bridge.arrival_radius" value="2.5"/>
    </vType>
    <!-- SUMO's persons on the footpaths (nets/buildings.*): sensed, not learning -->
    <vType id="walker" vClass="pedestrian" color="255,200,0"/>
    <!-- the plaza, 100 m x 80 m, crossed by two footpaths (y = 40 m and x = 50 m) -->
    <poly id="plaza" type="bridge.driving" color="200,200,200" fill="false" layer="-1"
          shape="0,0 100,0 100,80 0,80"/>
    <!-- obstacles in any run: a kiosk and a fountain (an octagon 8 m across) -->
    <poly id="kiosk" type="bridge.obstacle" color="120,80,40" fill="true" layer="1"
          shape="20,15 26,15 26,21 20,21"/>
    <poly id="fountain" type="bridge.obstacle" color="60,120,220" fill="true" layer="1"
          shape="76,52 74.83,54.83 72,56 69.17,54.83 68,52 69.17,49.17 72,48 74.83,49.17"/>
    <!-- buildings as polyconvert writes them from OSM (type building, or building.VALUE
         with osm.keep-full-type): obstacles with bridge.buildings on. The library crosses
         the plaza's northern edge (clipped to it); the shed lies outside (left out). -->
    <poly id="hall" type="building" color="255,230,230" fill="true" layer="-1"
          shape="10,52 35,52 35,70 10,70 10,52"/>
    <poly id="shop" type="building.yes" color="255,230,230" fill="true" layer="-1"
          shape="65,10 85,10 85,28 65,28 65,10"/>
    <poly id="library" type="building" color="255,230,230" fill="true" layer="-1"
          shape="62,66 90,66 90,95 62,95 62,66"/>
    <poly id="shed" type="building" color="255,230,230" fill="true" layer="-1"
          shape="115,0 125,0 125,15 115,15 115,0"/>
</additional>
