#!/usr/bin/env bash
# Walls from a real town's buildings: Bad Hersfeld of DLR-TS/sumo-scenarios (its net and its
# 11 290 OSM building polygons, byte for byte), a 150 m square of the town centre as the
# driving polygon with bridge.buildings and bridge.walls on, 20 learners of the walled
# variant (lambda and extents given for the paper's car: bridge.lambda_units=paper), 600 s.
#   GITDIR=sumo-scenarios/.git ROOT=runs/cities bash scenarios/cities/hersfeld.sh
set -euo pipefail
GITDIR=${GITDIR:?the .git folder of a clone of https://github.com/DLR-TS/sumo-scenarios}
COMMIT=629e34cb444db1c7c48c852760af7b4349248837
D=${ROOT:-runs/cities}/hersfeld
mkdir -p "$D"
git --git-dir="$GITDIR" show "$COMMIT:BadHersfeld/osm/osm_edited.net.xml.gz" > "$D/net.net.xml.gz"
git --git-dir="$GITDIR" show "$COMMIT:BadHersfeld/osm/osm_polygons.add.xml" > "$D/osm_polygons.add.xml"
cat > "$D/learners.add.xml" <<'X'
<?xml version="1.0" encoding="UTF-8"?>
<additional>
    <vType id="learner" length="5.2" width="2.8" minGap="2.5" maxSpeed="0.2" color="0,160,255" guiShape="passenger">
        <param key="bridge.variant" value="walled"/>
        <param key="bridge.lambda_units" value="paper"/>
        <param key="bridge.arrival_radius" value="13"/>
        <param key="bridge.buildings" value="on"/>
        <param key="bridge.walls" value="on"/>
    </vType>
    <poly id="bridge.area" type="bridge.driving" color="200,200,200" fill="false" layer="-1"
          shape="6300,5100 6450,5100 6450,5250 6300,5250"/>
</additional>
X
{ echo '<routes>'
  for i in $(seq 0 19); do echo "    <vehicle id=\"learner.$i\" type=\"learner\" depart=\"0\"/>"; done
  echo '</routes>'; } > "$D/learners.rou.xml"
cat > "$D/run.sumocfg" <<'X'
<?xml version="1.0" encoding="UTF-8"?>
<sumoConfiguration>
    <input>
        <net-file value="net.net.xml.gz"/>
        <route-files value="learners.rou.xml"/>
        <additional-files value="osm_polygons.add.xml,learners.add.xml"/>
    </input>
</sumoConfiguration>
X
python -m bridge run "$D/run.sumocfg" --steps 600 --seed 0 --quiet --out "$D/out"
python - "$D/out/summary.json" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
m = s["metrics"]
print(s["status"], "obstacles", len(s["config"]["world"]["obstacles"]),
      "arrivals", m["arrivals"], "collision events", m["collision_events"],
      "wall contact events", m["wall_contact_events"],
      "steps outside", m["steps_outside_area"], "steps/s", round(s["steps_per_s"]))
PY
