<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-15 20:15:19.863983 by Eclipse SUMO randomTrips.py v1.28.0
<configuration>
    <net-file value="/tmp/pt12d/town0/net.xml"/>
    <output-trip-file value="/tmp/pt12d/town0/peds.rou.xml"/>
    <persons value="True"/>
    <prefix value="p"/>
    <seed value="5"/>
    <end value="20.0"/>
    <period value="1.3"/>
</configuration>
-->

<!-- generated on 2026-12-15T20:15:19.839561+00:00 by Eclipse SUMO duarouter 1.28.0
<duarouterConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/duarouterConfiguration.xsd">

    <input>
        <net-file value="/tmp/pt12d/town0/net.xml"/>
        <route-files value="/tmp/pt12d/town0/peds.rou.xml"/>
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
        <walk edges="B2A2 B1B2 B0B1 C0B0"/>
    </person>
    <person id="p1" depart="1.30">
        <walk edges="C1B1 C1C2 C2B2"/>
    </person>
    <person id="p2" depart="2.60">
        <walk edges="C0B0 C0C1 C1C2 C2B2"/>
    </person>
    <person id="p3" depart="3.90">
        <walk edges="A0A1 A0B0 B1B0"/>
    </person>
    <person id="p4" depart="5.20">
        <walk edges="C2B2 B2B1"/>
    </person>
    <person id="p5" depart="6.50">
        <walk edges="C1C2 B1C1 A1B1 A1A0"/>
    </person>
    <person id="p6" depart="7.80">
        <walk edges="B1B0 A1B1 A2A1"/>
    </person>
    <person id="p7" depart="9.10">
        <walk edges="B1C1"/>
    </person>
    <person id="p8" depart="10.40">
        <walk edges="A0A1 A2A1"/>
    </person>
    <person id="p9" depart="11.70">
        <walk edges="A2B2 B2C2 C1C2"/>
    </person>
    <person id="p10" depart="13.00">
        <walk edges="C0C1 B1C1 A1B1 A1A2"/>
    </person>
    <person id="p11" depart="14.30">
        <walk edges="C1B1 A1B1 A1A2"/>
    </person>
    <person id="p12" depart="15.60">
        <walk edges="B2A2 A1A2"/>
    </person>
    <person id="p13" depart="16.90">
        <walk edges="A0A1 A0B0 B0C0 C1C0"/>
    </person>
    <person id="p14" depart="18.20">
        <walk edges="A2A1"/>
    </person>
    <person id="p15" depart="19.50">
        <walk edges="C2C1 C1C0"/>
    </person>
</routes>
