<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-15 20:15:58.326436 by Eclipse SUMO randomTrips.py v1.28.0
<configuration>
    <net-file value="/tmp/pt12/grid0/grid.net.xml"/>
    <output-trip-file value="/tmp/pt12/grid0/peds.rou.xml"/>
    <persons value="True"/>
    <prefix value="p"/>
    <seed value="2"/>
    <end value="60.0"/>
    <period value="2.0"/>
</configuration>
-->

<!-- generated on 2026-12-15T20:15:58.290646+00:00 by Eclipse SUMO duarouter 1.28.0
<duarouterConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/duarouterConfiguration.xsd">

    <input>
        <net-file value="/tmp/pt12/grid0/grid.net.xml"/>
        <route-files value="/tmp/pt12/grid0/peds.rou.xml"/>
    </input>

    <output>
        <output-file value="routes.rou.xml"/>
        <alternatives-output value="NUL"/>
    </output>

    <report>
        <no-warnings value="true"/>
        <ignore-errors value="true"/>
        <no-step-log value="true"/>
    </report>

</duarouterConfiguration>
-->

<routes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/routes_file.xsd">
    <person id="p0" depart="0.00">
        <walk edges="D2D3"/>
    </person>
    <person id="p1" depart="2.00">
        <walk edges="A1A0 A1B1"/>
    </person>
    <person id="p2" depart="4.00">
        <walk edges="D1C1 C1C2 C2C3 C3B3"/>
    </person>
    <person id="p3" depart="6.00">
        <walk edges="C2C1 B1C1 B1B0"/>
    </person>
    <person id="p4" depart="8.00">
        <walk edges="C1C2"/>
    </person>
    <person id="p5" depart="10.00">
        <walk edges="C1B1 B1B2 A2B2"/>
    </person>
    <person id="p6" depart="12.00">
        <walk edges="B2C2 B2B1"/>
    </person>
    <person id="p7" depart="14.00">
        <walk edges="C2D2 D3D2"/>
    </person>
    <person id="p8" depart="16.00">
        <walk edges="D2D3 D1D2 D0D1 C0D0"/>
    </person>
    <person id="p9" depart="18.00">
        <walk edges="B3A3 B2B3 B1B2 B0B1 B0C0"/>
    </person>
    <person id="p10" depart="20.00">
        <walk edges="A0B0"/>
    </person>
    <person id="p11" depart="22.00">
        <walk edges="B3B2 B1B2"/>
    </person>
    <person id="p12" depart="24.00">
        <walk edges="B2B1 B2C2 C2D2 D1D2"/>
    </person>
    <person id="p13" depart="26.00">
        <walk edges="C0C1 C0D0"/>
    </person>
    <person id="p14" depart="28.00">
        <walk edges="B0B1 A0B0"/>
    </person>
    <person id="p15" depart="30.00">
        <walk edges="B1B2 A2B2 A2A3"/>
    </person>
    <person id="p16" depart="32.00">
        <walk edges="C0B0 C0C1 C1C2 C2D2 D3D2"/>
    </person>
    <person id="p17" depart="34.00">
        <walk edges="C2C1 B2C2 A2B2 A3A2"/>
    </person>
    <person id="p18" depart="36.00">
        <walk edges="D1D2 D0D1 D0C0"/>
    </person>
    <person id="p19" depart="38.00">
        <walk edges="C3B3 C2C3 D2C2"/>
    </person>
    <person id="p20" depart="40.00">
        <walk edges="C3C2 C3D3"/>
    </person>
    <person id="p21" depart="42.00">
        <walk edges="B1C1 C1C2 C2D2 D3D2"/>
    </person>
    <person id="p22" depart="44.00">
        <walk edges="D3C3 B3C3 B2B3 A2B2"/>
    </person>
    <person id="p23" depart="46.00">
        <walk edges="C3C2 C2D2"/>
    </person>
    <person id="p24" depart="48.00">
        <walk edges="B3B2 B1B2 B1C1 C0C1"/>
    </person>
    <person id="p25" depart="50.00">
        <walk edges="B3C3 C2C3 C2D2 D2D1"/>
    </person>
    <person id="p26" depart="52.00">
        <walk edges="C0B0 C0D0 D0D1"/>
    </person>
    <person id="p27" depart="54.00">
        <walk edges="B1C1 C1D1 D1D2"/>
    </person>
    <person id="p28" depart="56.00">
        <walk edges="D2C2 B2C2 B3B2"/>
    </person>
    <person id="p29" depart="58.00">
        <walk edges="C1B1 C1D1 D2D1"/>
    </person>
</routes>
