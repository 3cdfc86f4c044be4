<?xml version="1.0" encoding="UTF-8"?>
<!-- Realistic units: maxSpeed 10 m/s x step-length 0.1 s = 1 m per model unit, so the
     5 m x 1.8 m car is 5 x 1.8 units (the paper's is 260 x 140).
     lambda scales with size^3: phi1 = lambda1 / d^3 and phi2 ~ lambda2 dv.dr / d^4 are
     unchanged when every length grows by k and lambda by k^3. Scaled from the paper's
     260-unit car to this 5-unit one: lambda x (5/260)^3 = lambda x 7.1e-6, i.e. the
     paper's 1e6 -> 7.1 and the stabilised variant's 3e7 -> 213 (MODEL.md). 213 with
     log1p inputs and grad_clip 1 is used: the faithful 7.1 lets the cars pass at about
     lambda^(1/3) = 2 m, narrower than a car (measured in the standalone world, 30 cars,
     2000 steps: 7.1 raw 13.7 collision events per 1000 car-steps and NaN; 213 stabilised
     0.03). The arrival radius is half a car length, 2.5 m. -->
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
    <!-- an irregular hexagonal plaza, about 130 m x 120 m (1.1 ha) -->
    <poly id="plaza" type="bridge.driving" color="200,200,200" fill="false" layer="-1"
          shape="0,0 80,-10 120,30 110,90 40,110 -10,60"/>
</additional>
