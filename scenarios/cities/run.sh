#!/usr/bin/env bash
# The cities of setup.sh (those it wrote), as a user runs them: plain SUMO, then the bridge (A: learners
# off the road, B: over a street), then bridge analyse on the run's FCD; SUMO's trips of
# the plain run and of A compared attribute for attribute. One process at a time.
#   ROOT=runs/cities bash scenarios/cities/run.sh    (from the checkout, environment active)
set -uo pipefail
ROOT=${ROOT:-runs/cities}
SUMO=$(python -c "import sumo, os; print(os.path.join(sumo.SUMO_HOME, 'bin', 'sumo'))")
for city in bologna doerpfeld hamburg wildau brunswick luebeck pasubio ingolstadt cologne; do
  D=$ROOT/$city; O=$D/out; [ -e "$D/A.sumocfg" ] || continue; rm -rf "$O"; mkdir -p "$O"
  # Bologna, Doerpfeld, Brunswick, Pasubio: their first 900 s of SUMO time, the bridge's
  # 898 model steps and its two first steps (the learners' departure onto the depot, their
  # spawns); Hamburg: its sumocfg's own <end> (1200 s), where the bridge's default ends SUMO
  # too; Wildau (7010 s), Luebeck, Ingolstadt and Cologne (3600 s each) likewise
  STEPS=(--steps 898)
  case $city in
    bologna) CFG=run.sumocfg; END=(--end 900) ;;
    doerpfeld) CFG=all_modes.sumocfg; END=(--end 51200) ;;
    hamburg) CFG=run_simulation.sumocfg; END=(); STEPS=() ;;
    wildau) CFG=flow1_Spaet.sumocfg; END=(); STEPS=() ;;
    brunswick) CFG=osm.sumocfg; END=(--end 900) ;;
    luebeck) CFG=port_tutorial.sumocfg; END=(); STEPS=() ;;
    pasubio) CFG=run.sumocfg; END=(--end 900) ;;
    ingolstadt) CFG=ingolstadt21.sumocfg; END=(); STEPS=() ;;
    cologne) CFG=cologne8.sumocfg; END=(); STEPS=() ;;
  esac
  (cd "$D" && "$SUMO" -c $CFG "${END[@]}" --tripinfo-output out/plain.trips.xml --no-step-log > out/plain.log 2>&1)
  for V in A B; do
    python -m bridge run "$D/$V.sumocfg" "${STEPS[@]}" --quiet --out "$O/run$V" > "$O/run$V.out" 2> "$O/run$V.err"
    echo "$city $V: exit $?, $(python -c "import json, sys; s = json.load(open(sys.argv[1])); print(s['status'], 'seed', s['seed'], s['seed_from'] + ',', 'lost learners', s['lost_learners'])" "$O/run$V/summary.json")"
    mv "$D/$V.trips.xml" "$O/" 2>/dev/null
    python -m bridge analyse "$O/run$V/fcd.parquet" --out "$O/analysis$V" > "$O/analysis$V.txt" 2>&1
    echo "  analyse: exit $?, $(grep -m1 'collision events ' "$O/analysis$V.txt")"
  done
  python - "$O/plain.trips.xml" "$O/A.trips.xml" <<'PY'
import sys
import xml.etree.ElementTree as ET

def trips(path):
    return {(e.tag, e.get("id")): e.attrib for e in ET.parse(path).getroot()}

plain, bridge = trips(sys.argv[1]), trips(sys.argv[2])
same = sum(plain[k] == bridge.get(k) for k in plain)
print(f"  A against plain SUMO: {len(plain)} trips and walks, {same} equal in every attribute,",
      f"{len(set(bridge) - set(plain))} only with the bridge")
PY
done
