<?xml version="1.0" encoding="UTF-8"?>
<!-- Learners at road speeds in the paper's regime: maxSpeed 15 m/s (the model drives
     at 0.5 to 0.8 of it: 7.5 to 12 m/s) at SUMO's 0.1 s step would move the 5 m car 1.5 m
     (3/10 of its length) per step, 78x the paper's 1/260.
     bridge.substeps auto takes K = ceil(15 m/s x 0.1 s x 260 / 5 m) = 78 model steps per
     SUMO step: one model step is 0.1 s / 78, one model unit 15 m/s x 0.1 s / 78 = 1.92 cm,
     so the car is 260 x 93.6 units as the paper's (260 x 140) is long, and the paper's
     lambdas keep their meaning (passing distance lambda^(1/3) in the paper's units). The
     stabilised variant (log1p inputs, gradient clip 1, lambda1 = lambda2 = 3e7) keeps the
     networks finite. The arrival radius is the default, half a car length (2.5 m). -->
<additional>
    <!-- SUMO's own traffic on the street (50 km/h) and pedestrians: sensed, not learning -->
    <vType id="car" vClass="passenger" length="5" width="1.8" minGap="2.5" maxSpeed="13.89"
           color="255,60,0"/>
    <vType id="walker" vClass="pedestrian" color="255,200,0"/>
    <vType id="road_car" length="5" width="1.8" minGap="2.5" maxSpeed="15"
           color="0,160,255" guiShape="passenger">
        <param key="bridge.substeps" value="auto"/>
        <param key="bridge.variant" value="stabilised"/>
    </vType>
    <!-- the plaza: 100 m x 54 m between the street's northern sidewalk (y = 3.2..5.2 m)
         and the footpath (y = 68.5..71.5 m); it does not confine the cars -->
    <poly id="plaza" type="bridge.driving" color="200,200,200" fill="false" layer="-1"
          shape="0,8 100,8 100,62 0,62"/>
</additional>
