#!/usr/bin/env bash
# Seven public real-city scenarios of DLR-TS/sumo-scenarios (Bologna Acosta with pedestrians
# and buses; Berlin Doerpfeldstr with trams, bikes and parking; the TAVF Hamburg test field
# with 7000 cars and trucks in 20 min; Wildau's afternoon flows on a version 1.9 net; the
# port tutorials of Brunswick, with ships, trains and 1200 walkers, and of Luebeck; Bologna
# Pasubio with buses and detectors), copied byte for byte into
# $ROOT/{bologna,doerpfeld,hamburg,wildau,brunswick,luebeck,pasubio}, and the learners
# added by extra files only: a route file of 20
# learners, an additional file with the learning vType and a 40 m bridge.driving square (A:
# an open block >= 12 m from any lane; B: over a street), a copy of their sumocfg naming both.
#   git clone https://github.com/DLR-TS/sumo-scenarios && GITDIR=sumo-scenarios/.git ROOT=runs/cities bash scenarios/cities/setup.sh
# With RESCO_GITDIR, the .git folder of a clone of https://github.com/LucasAlegre/sumo-rl,
# two more: RESCO's Ingolstadt (21 signals, 4283 trips, a net at UTM-sized coordinates) and
# Cologne (8 signals, 2046 trips), each an hour of morning or afternoon traffic, into
# $ROOT/{ingolstadt,cologne}.
# then scenarios/cities/run.sh (scenarios/README.md, "Nine real cities").
set -euo pipefail
GITDIR=${GITDIR:?the .git folder of a clone of https://github.com/DLR-TS/sumo-scenarios}
COMMIT=629e34cb444db1c7c48c852760af7b4349248837
ROOT=${ROOT:-runs/cities}
mkdir -p "$ROOT/src"
BS=port_tutorials/port_brunswick LB=port_tutorials/port_lübeck
# the ports' files their sumocfgs name (their folders also hold OSM extracts not needed here)
git --git-dir="$GITDIR" archive "$COMMIT" bologna/acosta_persontrips Doerpfeldstr TAVF-Hamburg Wildau \
  bologna/pasubio $BS/{osm.sumocfg,osm.net.xml.gz,osm_pt.rou.xml,osm.passenger.trips.xml} \
  $BS/{osm.truck.trips.xml,osm.pedestrian.rou.xml,osm.rail.trips.xml,osm.ship.trips.xml} \
  $BS/{osm.poly.xml,osm_stops.add.xml,osm.view.xml} \
  $LB/{port_tutorial.sumocfg,port.net.xml.gz,veh.rou.xml,osm.poly.xml,stops.add.xml,osm.view.xml} \
  | tar -x -C "$ROOT/src"
RESCO_COMMIT=41e4c63eb4652c27ec18bc553048bb251f01cddf R=sumo_rl/nets/RESCO
[ -n "${RESCO_GITDIR:-}" ] && git --git-dir="$RESCO_GITDIR" archive "$RESCO_COMMIT" \
  $R/ingolstadt21/ingolstadt21.{sumocfg,net.xml,rou.xml} $R/cologne8/cologne8.{sumocfg,net.xml,rou.xml} \
  | tar -x -C "$ROOT/src"
for d in bologna doerpfeld hamburg wildau brunswick luebeck pasubio ingolstadt cologne; do [ -e "$ROOT/$d" ] && { echo "$ROOT/$d exists: set ROOT to a fresh folder" >&2; exit 1; }; done
cp -r "$ROOT/src/bologna/acosta_persontrips" "$ROOT/bologna"
cp -r "$ROOT/src/Doerpfeldstr" "$ROOT/doerpfeld"
cp -r "$ROOT/src/TAVF-Hamburg" "$ROOT/hamburg"
cp -r "$ROOT/src/Wildau" "$ROOT/wildau"
cp -r "$ROOT/src/$BS" "$ROOT/brunswick"
cp -r "$ROOT/src/$LB" "$ROOT/luebeck"
cp -r "$ROOT/src/bologna/pasubio" "$ROOT/pasubio"
if [ -n "${RESCO_GITDIR:-}" ]; then
  cp -r "$ROOT/src/$R/ingolstadt21" "$ROOT/ingolstadt"
  cp -r "$ROOT/src/$R/cologne8" "$ROOT/cologne"
fi

# learning vType: the README's scenarios/polygon.add.xml car (5.2 m x 2.8 m, maxSpeed 0.2 m/s),
# lambdas given for the paper's 260-unit car and rescaled (bridge.lambda_units=paper);
# with the cities' 1 s step one model unit = 0.2 m, the car is 26 x 14 units.
vtype() { cat <<'X'
    <vType id="learner" length="5.2" width="2.8" minGap="2.5" maxSpeed="0.2"
           color="0,160,255" guiShape="passenger">
        <param key="bridge.lambda1" value="1e6"/>
        <param key="bridge.lambda2" value="1e6"/>
        <param key="bridge.lambda_units" value="paper"/>
        <param key="bridge.eta" value="0.5"/>
        <param key="bridge.recurrence" value="elman"/>
        <param key="bridge.order" value="1"/>
        <param key="bridge.arrival_radius" value="13"/>
    </vType>
X
}
square() { # cx cy side -> shape
  python3 -c "import sys; x,y,s=map(float,sys.argv[1:]); h=s/2; print(f'{x-h:.2f},{y-h:.2f} {x+h:.2f},{y-h:.2f} {x+h:.2f},{y+h:.2f} {x-h:.2f},{y+h:.2f}')" "$@"
}
addfile() { # out cx cy what
  { echo '<?xml version="1.0" encoding="UTF-8"?>'
    echo "<!-- learners for bridge: $4 -->"
    echo '<additional>'; vtype
    echo "    <poly id=\"bridge.area\" type=\"bridge.driving\" color=\"200,200,200\" fill=\"false\" layer=\"-1\" shape=\"$(square $2 $3 40)\"/>"
    echo '</additional>'; } > "$1"
}
roufile() { # out depart
  { echo '<?xml version="1.0" encoding="UTF-8"?>'
    echo '<routes>'
    for i in $(seq 0 19); do echo "    <vehicle id=\"learner.$i\" type=\"learner\" depart=\"$2\"/>"; done
    echo '</routes>'; } > "$1"
}
# the squares' centres, found with sumolib: OPEN = a 40 m square >= 12 m from every lane's
# edge (lane centre line minus half width, internal lanes included); STREET = the middle of
# a passenger edge near the net's centre
addfile "$ROOT/bologna/A.add.xml" 910.0 680.0 "open block, 40 m square >= 12.9 m from any lane"
addfile "$ROOT/bologna/B.add.xml" 972.2 734.0 "street: 40 m square centred on edge 171"
roufile "$ROOT/bologna/learners.rou.xml" 0
addfile "$ROOT/doerpfeld/A.add.xml" 2844.7 935.0 "open block, 40 m square >= 12.0 m from any lane"
addfile "$ROOT/doerpfeld/B.add.xml" 2853.7 992.0 "street: 40 m square centred on edge 25771472#2"
roufile "$ROOT/doerpfeld/learners.rou.xml" 50300
addfile "$ROOT/hamburg/A.add.xml" 2312.8 1806.8 "open block, 40 m square >= 24.4 m from any lane"
addfile "$ROOT/hamburg/B.add.xml" 2226.2 1800.5 "street: 40 m square centred on edge 139083719#1"
roufile "$ROOT/hamburg/learners.rou.xml" 0
addfile "$ROOT/wildau/A.add.xml" 1977.4 3368.3 "open block, 40 m square >= 111.7 m from any lane"
addfile "$ROOT/wildau/B.add.xml" 1879.5 3138.6 "street: 40 m square centred on edge 124266855#7"
roufile "$ROOT/wildau/learners.rou.xml" 53990
addfile "$ROOT/brunswick/A.add.xml" 8230.0 6910.0 "open block, 40 m square >= 39.6 m from any lane"
addfile "$ROOT/brunswick/B.add.xml" 8038.2 6108.1 "street: 40 m square centred on edge -146902424#0"
roufile "$ROOT/brunswick/learners.rou.xml" 0
addfile "$ROOT/luebeck/A.add.xml" 10230.6 7578.0 "open block, 40 m square >= 14.1 m from any lane"
addfile "$ROOT/luebeck/B.add.xml" 10330.6 7240.1 "street: 40 m square centred on edge -90582674#2"
roufile "$ROOT/luebeck/learners.rou.xml" 0
addfile "$ROOT/pasubio/A.add.xml" 910.0 590.0 "open block, 40 m square >= 44.1 m from any lane"
addfile "$ROOT/pasubio/B.add.xml" 973.1 665.0 "street: 40 m square centred on edge 98"
roufile "$ROOT/pasubio/learners.rou.xml" 0
if [ -n "${RESCO_GITDIR:-}" ]; then
addfile "$ROOT/ingolstadt/A.add.xml" 212475.9 452061.4 "open block, 40 m square >= 19.9 m from any lane"
addfile "$ROOT/ingolstadt/B.add.xml" 212548.8 452111.2 "street: 40 m square centred on edge -24634510#5"
roufile "$ROOT/ingolstadt/learners.rou.xml" 57600
addfile "$ROOT/cologne/A.add.xml" 14111.2 17566.4 "open block, 40 m square >= 24.2 m from any lane"
addfile "$ROOT/cologne/B.add.xml" 14059.1 17507.5 "street: 40 m square centred on edge 23840935"
roufile "$ROOT/cologne/learners.rou.xml" 25200
fi

for V in A B; do
cat > "$ROOT/bologna/$V.sumocfg" <<X
<?xml version="1.0" encoding="UTF-8"?>
<!-- copy of bologna/acosta_persontrips/run.sumocfg; + learners.rou.xml, $V.add.xml; outputs renamed -->
<sumoConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/sumoConfiguration.xsd">
    <input>
        <net-file value="acosta_peds.net.xml"/>
        <route-files value="acosta.rou.xml,persontrips.rou.xml,acosta_busses.rou.xml,learners.rou.xml"/>
        <additional-files value="acosta_vtypes.add.xml,acosta_bus_stops.add.xml,acosta_tls2.add.xml,$V.add.xml"/>
    </input>
    <output>
        <tripinfo-output value="$V.trips.xml"/>
        <stop-output value="$V.stops.xml"/>
    </output>
    <processing>
        <pedestrian.striping.reserve-oncoming value="0.34"/>
    </processing>
    <report>
        <log value="$V.log"/>
        <no-step-log value="true"/>
        <duration-log.statistics value="true"/>
    </report>
    <gui_only>
        <gui-settings-file value="settings.gui.xml"/>
    </gui_only>
</sumoConfiguration>
X
cat > "$ROOT/doerpfeld/$V.sumocfg" <<X
<?xml version="1.0" encoding="UTF-8"?>
<!-- copy of Doerpfeldstr/all_modes.sumocfg; + learners.rou.xml, $V.add.xml; + tripinfo/log -->
<configuration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/sumoConfiguration.xsd">
    <input>
        <net-file value="net.net.xml.gz"/>
        <route-files value="samplertrips.rou.xml,samplertrips_bike.rou.xml,parking_heavy.rou.xml,parking_vehicle.rou.xml,pt_lines.rou.xml,learners.rou.xml"/>
        <additional-files value="vtypes.add.xml,additional_bike.add.xml,additional.add.xml,stops.add.xml,tram_tls.add.xml,$V.add.xml"/>
    </input>
    <output>
        <tripinfo-output value="$V.trips.xml"/>
    </output>
    <time>
        <begin value="50300"/>
        <end value="54100"/>
    </time>
    <processing>
        <time-to-teleport value="100"/>
        <time-to-teleport.bidi value="70"/>
    </processing>
    <report>
        <log value="$V.log"/>
        <duration-log.statistics value="true"/>
    </report>
</configuration>
X
# Hamburg's own file lists (spaces after the commas) and its <seed> outside <random_number>
# are kept as they are: SUMO reads them so
sed -e "s|busStops.add.xml\"/>|busStops.add.xml, $V.add.xml\"/>|" \
    -e "s|LKW_automatic.rou.xml\"/>|LKW_automatic.rou.xml, learners.rou.xml\"/>|" \
    -e "s|simulation.log.txt|$V.log|" \
    -e "s|</report>|</report>\n    <output><tripinfo-output value=\"$V.trips.xml\"/></output>|" \
    "$ROOT/hamburg/run_simulation.sumocfg" > "$ROOT/hamburg/$V.sumocfg"
sed -e "s|<route-files value=\"flows_SUMOV2.2.rou.xml\"/>|<route-files value=\"flows_SUMOV2.2.rou.xml,learners.rou.xml\"/>\n\t\t<additional-files value=\"$V.add.xml\"/>|" \
    -e "s|</time>|</time>\n\t<output><tripinfo-output value=\"$V.trips.xml\"/></output>|" \
    "$ROOT/wildau/flow1_Spaet.sumocfg" > "$ROOT/wildau/$V.sumocfg"
sed -e 's|osm.ship.trips.xml"/>|osm.ship.trips.xml,learners.rou.xml"/>|' \
    -e "s|osm_stops.add.xml\"/>|osm_stops.add.xml,$V.add.xml\"/>|" \
    -e "s|</report>|</report>\n    <output><tripinfo-output value=\"$V.trips.xml\"/></output>|" \
    "$ROOT/brunswick/osm.sumocfg" > "$ROOT/brunswick/$V.sumocfg"
sed -e 's|veh.rou.xml"/>|veh.rou.xml,learners.rou.xml"/>|' \
    -e "s|stops.add.xml\"/>|stops.add.xml,$V.add.xml\"/>|" \
    -e "s|</report>|</report>\n    <output><tripinfo-output value=\"$V.trips.xml\"/></output>|" \
    "$ROOT/luebeck/port_tutorial.sumocfg" > "$ROOT/luebeck/$V.sumocfg"
sed -e 's|pasubio.rou.xml"/>|pasubio.rou.xml,learners.rou.xml"/>|' \
    -e "s|pasubio_tls.add.xml\"/>|pasubio_tls.add.xml,$V.add.xml\"/>|" \
    -e "s|tripinfos.xml|$V.trips.xml|" -e "s|sumo_log.txt|$V.log|" \
    "$ROOT/pasubio/run.sumocfg" > "$ROOT/pasubio/$V.sumocfg"
for c in ingolstadt:ingolstadt21 cologne:cologne8; do
  [ -n "${RESCO_GITDIR:-}" ] || break
  sed -e "s|${c#*:}.rou.xml\"/>|${c#*:}.rou.xml,learners.rou.xml\"/>\n    <additional-files value=\"$V.add.xml\"/>|" \
      -e "s|</time>|</time>\n  <output><tripinfo-output value=\"$V.trips.xml\"/></output>|" \
      "$ROOT/${c%:*}/${c#*:}.sumocfg" > "$ROOT/${c%:*}/$V.sumocfg"
done
done
echo "written: $ROOT/{bologna,doerpfeld,hamburg,wildau,brunswick,luebeck,pasubio${RESCO_GITDIR:+,ingolstadt,cologne}}/{A,B}.{add.xml,sumocfg}, learners.rou.xml"
