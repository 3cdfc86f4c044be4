"""A city scenario as SUMO's users write them, built here from SUMO's own tools, run by
the bridge unmodified: a gzip'd ``netgenerate`` grid with sidewalks and crossings,
gzip'd routes with clock-format times, bus lines out of ``begin`` order (SUMO departs
them), a vTypeDistribution, random (Poisson) flows, persons with walking plans and a
personFlow, a sumocfg without ``<seed>`` and a comma-and-space file list; the learners
and their driving polygon in an additional file, once over an empty block, once over a
street.

With the learners off the road SUMO's own trips, walks and statistics equal a plain
``sumo`` run of the same files bit for bit, and the learners are in none of them.
"""

import gzip
import json
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from bridge.cli import main
from bridge.core.errors import ConfigError
from bridge.sumo.files import check_sorted, marked, parse_xml, scan_route_file

BIN = Path(sys.executable).parent
#: + 2 (the learners' departure onto the depot, their spawns) = 400 SUMO steps of 0.5 s:
#: the plain run's 200 s, in which most trips end
STEPS = 398

ROUTES = """<?xml version="1.0" encoding="UTF-8"?>
<routes>
    <vTypeDistribution id="mix">
        <vType id="car" probability="0.7"/>
        <vType id="van" length="7" sigma="0.7" speedDev="0.2" probability="0.3"/>
    </vTypeDistribution>
    <vType id="bus" vClass="bus" length="12"/>
    <route id="north" edges="A0A1 A1A2 A2A3"/>
    <route id="east" edges="A1B1 B1C1 C1D1"/>
    <!-- public transport in timetable order, not begin order: SUMO departs both -->
    <flow id="bus_19" line="19" type="bus" route="east" begin="0:00:10" end="0:03:00"
          period="60"/>
    <flow id="bus_910" line="910" type="bus" route="north" begin="0" end="0:03:00"
          period="90"/>
    <trip id="early" type="mix" depart="0:00:00" from="D3C3" to="B0A0"/>
    <flow id="commuters" type="mix" begin="0:00:02" end="0:02:30" period="exp(0.4)"
          from="A3B3" to="C0D0"/>
    <flow id="through" type="mix" begin="0:00:05" end="0:02:30" period="exp(0.3)"
          from="D1C1" to="B2A2"/>
    <vehicle id="late" type="mix" depart="0:00:40" route="east"/>
</routes>
"""
PEOPLE = """<?xml version="1.0" encoding="UTF-8"?>
<routes>
    <person id="shopper" depart="0:00:01">
        <walk from="A0B0" to="B0B1"/>
        <stop edge="B0B1" duration="10" endPos="50"/>
        <walk from="B0B1" to="B1C1"/>
    </person>
    <personFlow id="walkers" begin="0:00:03" end="0:01:30" period="exp(0.4)">
        <walk from="B0C0" to="C0C1" arrivalPos="20"/>
    </personFlow>
    <person id="stroller" depart="0:01:00.5">
        <walk from="D2D1" to="D1C1"/>
    </person>
</routes>
"""
LEARNERS = """<?xml version="1.0" encoding="UTF-8"?>
<additional>
    <vType id="learner" length="5" width="1.8" maxSpeed="2">{asked}
        <param key="bridge.lambda1" value="213"/>
        <param key="bridge.lambda2" value="213"/>
        <param key="bridge.inputs" value="log1p"/>
        <param key="bridge.grad_clip" value="1"/>
    </vType>
    <poly id="area" type="bridge.driving" color="0,200,0" shape="{shape}"/>
{learners}
</additional>
"""
CONFIG = """<?xml version="1.0" encoding="UTF-8"?>
<configuration>
    <input>
        <net-file value="city.net.xml.gz"/>
        <route-files value="city.rou.xml.gz, people.rou.xml.gz"/>
        <additional-files value="{additional}"/>
    </input>
    <time><begin value="0"/><end value="0:03:20"/><step-length value="0.5"/></time>
    <output>
        <tripinfo-output value="tripinfo.xml"/>
        <statistic-output value="statistics.xml"/>
    </output>
    <report><no-step-log value="true"/><duration-log.statistics value="true"/></report>
</configuration>
"""
#: the driving polygons (m): inside the block between the streets at x, y = 100 and 200
#: (sidewalks and junctions end 10 m before it); across the street B1C1 (y = 100)
BLOCK = "120,120 180,120 180,180 120,180"
STREET = "120,80 180,80 180,130 120,130"


def tool(name: str, *args, cwd=None) -> None:
    subprocess.run([str(BIN / name), *args], check=True, capture_output=True, cwd=cwd)


def write_gz(path: Path, text: str) -> None:
    with gzip.open(path, "wt", encoding="UTF-8") as f:
        f.write(text)


@pytest.fixture(scope="module")
def city(tmp_path_factory) -> Path:
    """The scenario folder: plain.sumocfg (SUMO's traffic only), block.sumocfg,
    street.sumocfg and asked.sumocfg (with the learners' additional file)."""
    d = tmp_path_factory.mktemp("city")
    tool(
        "netgenerate",
        "--grid",
        "--grid.number",
        "4",
        "--grid.length",
        "100",
        "--sidewalks.guess",
        "--crossings.guess",
        "--tls.guess",
        "--offset.disable-normalization",
        "-o",
        str(d / "city.net.xml.gz"),
    )
    write_gz(d / "city.rou.xml.gz", ROUTES)
    write_gz(d / "people.rou.xml.gz", PEOPLE)
    # two learners leave after a minute: SUMO writes a tripinfo for a vehicle that leaves
    learners = "\n".join(
        f'    <trip id="L{k}" type="learner" depart="0:00:0{k}" from="A0A1" to="A1A2">'
        + ('<param key="bridge.stay" value="0:01:00"/>' if k < 2 else "")
        + "</trip>"
        for k in range(4)
    )
    # "asked": the user wants the learners in SUMO's tripinfo and statistics
    asked = '\n        <param key="has.tripinfo.device" value="true"/>'
    for name, shape, param in (
        ("block", BLOCK, ""),
        ("street", STREET, ""),
        ("asked", BLOCK, asked),
    ):
        text = LEARNERS.format(shape=shape, learners=learners, asked=param)
        (d / f"{name}.add.xml").write_text(text)
        (d / f"{name}.sumocfg").write_text(CONFIG.format(additional=f"{name}.add.xml"))
    (d / "plain.sumocfg").write_text(
        CONFIG.replace('\n        <additional-files value="{additional}"/>', "")
    )
    return d


def outputs(folder: Path, into: Path) -> dict:
    """SUMO's tripinfo and statistics written in ``folder``, moved to ``into``: id ->
    every attribute of each trip and walk; the statistics' elements but performance, of
    which only the simulated span (its wall-clock times differ)."""
    into.mkdir()
    for f in ("tripinfo.xml", "statistics.xml"):
        shutil.move(folder / f, into / f)
    trips = {}
    for el in ET.parse(into / "tripinfo.xml").getroot():
        trips[el.get("id")] = {**el.attrib, "plan": [(c.tag, dict(c.attrib)) for c in el]}
    stats = {}
    for el in ET.parse(into / "statistics.xml").getroot():
        keep = ("begin", "end", "duration") if el.tag == "performance" else el.attrib
        stats[el.tag] = {k: el.get(k) for k in keep}
    return {"trips": trips, "statistics": stats}


def plain_sumo(city: Path, into: Path) -> dict:
    tool("sumo", "-c", str(city / "plain.sumocfg"), cwd=city)
    return outputs(city, into)


def bridge_run(
    city: Path, name: str, tmp_path: Path, *extra, steps: int | None = STEPS
) -> tuple[int, dict, dict]:
    out = tmp_path / name
    given = [] if steps is None else ["--steps", str(steps)]
    code = main(
        ["run", str(city / f"{name}.sumocfg"), *given, "--quiet", "--out", str(out), *extra]
    )
    summary = json.loads((out / "summary.json").read_text())
    return code, summary, outputs(city, tmp_path / f"{name}-sumo")


def test_the_city_runs_with_learners_off_the_road_and_sumo_s_traffic_unchanged(city, tmp_path):
    """Every trip, walk and average SUMO writes equals the plain run's, attribute for
    attribute, under SUMO's default seed (the sumocfg has none); no learner in them.

    One difference is SUMO's and expected: the statistics' vehicle counts (loaded,
    inserted, running) count the learners, as SUMO counts every vehicle it loads. Without
    ``--steps`` SUMO runs the same 200 s as the plain run (the sumocfg's <end>): the
    model's 398 steps and the two before them (the learners' departure onto the depot,
    their spawns).
    """
    alone = plain_sumo(city, tmp_path / "plain")
    code, summary, with_learners = bridge_run(
        city, "block", tmp_path, "--", "--no-warnings", steps=None
    )
    assert code == 0
    assert summary["steps_done"] == STEPS
    assert summary["seed"] == 23423  # SUMO's default: the sumocfg has no <seed>
    assert summary["metrics"]["particle_steps"] >= 2 * 110 + 2 * (STEPS - 20)  # all learnt
    trips = alone["trips"]
    assert len([t for t in trips.values() if "vType" in t]) > 30  # cars and buses arrived
    assert {"bus_19.0", "bus_910.0", "late", "shopper"} <= set(trips)  # both bus lines ran
    assert len([t for t in trips if t.startswith("walkers")]) >= 5
    got = with_learners["trips"]
    assert not [t for t in got if t.startswith("L")]
    assert set(got) == set(trips)
    for k, trip in trips.items():
        assert got[k] == trip, k  # every attribute, devices included (no FCD device)
    stats, plain = dict(with_learners["statistics"]), dict(alone["statistics"])
    counts = {k: int(v) for k, v in stats.pop("vehicles").items()}
    more = {"loaded": 4, "inserted": 4, "running": 2, "waiting": 0}  # two learners left
    assert counts == {k: int(v) + more[k] for k, v in plain.pop("vehicles").items()}
    assert stats == plain  # teleports, safety, persons, trip and walk averages
    assert any("units long" in w for w in summary["warnings"])  # 5 units: far from 260


def test_the_city_runs_with_learners_over_a_street(city, tmp_path):
    """Over a street the learners meet SUMO's traffic (its trips may change); they still
    stay out of SUMO's outputs."""
    code, summary, with_learners = bridge_run(city, "street", tmp_path, "--", "--no-warnings")
    assert code == 0, summary
    assert summary["steps_done"] == STEPS
    assert not [t for t in with_learners["trips"] if t.startswith("L")]
    assert len(with_learners["trips"]) > 30


def test_learners_are_in_sumo_s_outputs_when_their_vtype_asks(city, tmp_path):
    """has.tripinfo.device="true" on the learning vType: the two learners that left have
    a tripinfo, and the statistics' trip average counts them."""
    alone = plain_sumo(city, tmp_path / "plain")
    code, _, got = bridge_run(city, "asked", tmp_path, "--", "--no-warnings")
    assert code == 0
    assert sorted(t for t in got["trips"] if t.startswith("L")) == ["L0", "L1"]
    count = got["statistics"]["vehicleTripStatistics"]["count"]
    assert int(count) == int(alone["statistics"]["vehicleTripStatistics"]["count"]) + 2


# -- SUMO's sorting rule, held to SUMO ---------------------------------------------------


def veh(i, t, extra=""):
    return f'<vehicle id="{i}" depart="{t}" route="r" {extra}/>'


def trip(i, t):
    return f'<trip id="{i}" depart="{t}" from="A0B0" to="B0C0"/>'


def flow(i, t, extra=""):
    begin = "" if t is None else f'begin="{t}"'
    return f'<flow id="{i}" {begin} end="150" number="2" route="r" {extra}/>'


def person(i, t):
    return f'<person id="{i}" depart="{t}"><walk edges="A0B0 B0C0"/></person>'


def person_flow(i, t):
    return (
        f'<personFlow id="{i}" begin="{t}" end="150" number="2"><walk edges="A0B0"/></personFlow>'
    )


LINE = 'line="19"'
#: name -> (entries in file order, --route-steps): each an ordering SUMO keeps or drops
ORDERINGS = {
    "sorted": ([trip("a", 0), flow("f", 10), person("p", 10), veh("b", "0:00:20")], 200),
    "vehicles": ([veh("a", 100), veh("b", 0)], 200),
    "trips": ([trip("a", 100), trip("b", 50)], 200),
    "flows": ([flow("f1", 100), flow("f2", 0)], 200),
    "bus lines": ([flow("bus_19", 100, LINE), flow("bus_910", 0, 'line="910"')], 200),
    "a line after a flow": ([flow("f1", 100), flow("bus", 0, LINE)], 200),
    "a flow after a line": ([flow("bus", 100, LINE), flow("f1", 0)], 200),
    "a flow without begin": ([veh("a", 5), flow("f", None)], 200),
    "a person after a vehicle": ([veh("a", 100), person("p", 0)], 200),
    "a vehicle after a personFlow": ([person_flow("pf", 100), veh("a", 30)], 200),
    "clock format": ([veh("a", "0:01:40"), veh("b", "99")], 200),
    "clock format, same time": ([veh("a", "0:01:40"), veh("b", "100"), veh("c", "0:0:1:40")], 200),
    "days": ([veh("a", "0:00:01:40.5"), veh("b", "100.4")], 200),
    "half a ms later": ([veh("a", "100.0005"), veh("b", "100")], 200),
    "less than half a ms": ([veh("a", "100.0004"), veh("b", "100")], 200),
    "departing at begin": ([veh("a", 100), veh("t", "begin"), veh("b", 100)], 200),
    "read at once": ([veh("a", 100), veh("b", 0), flow("f", 0)], 0),
}


def sumo_drops(net: Path, routes: Path, route_steps: float, tmp_path: Path) -> list[str]:
    """The entries of ``routes`` plain SUMO never inserts, in file order: those with no
    trip or walk in its tripinfo (unfinished ones written) by the end."""
    out = tmp_path / "tripinfo.xml"
    tool(
        "sumo",
        "-n",
        str(net),
        "-r",
        str(routes),
        "--route-steps",
        str(route_steps),
        "--end",
        "300",
        "--no-step-log",
        "--tripinfo-output",
        str(out),
        "--tripinfo-output.write-unfinished",
    )
    seen = {el.get("id") for el in ET.parse(out).getroot()}
    ids = [el.get("id") for el in ET.parse(routes).getroot() if el.tag != "route"]
    return [i for i in ids if i not in seen and not any(s.startswith(i + ".") for s in seen)]


@pytest.mark.parametrize("name", ORDERINGS)
def test_the_bridge_refuses_exactly_the_route_files_sumo_drops_entries_of(city, tmp_path, name):
    entries, route_steps = ORDERINGS[name]
    routes = tmp_path / "x.rou.xml"
    routes.write_text(
        '<routes>\n<route id="r" edges="A0B0 B0C0"/>\n' + "\n".join(entries) + "\n</routes>\n"
    )
    dropped = sumo_drops(city / "city.net.xml.gz", routes, route_steps, tmp_path)
    root = parse_xml(routes, "route-file")
    # the tree's check, and the scan of a route file without a vType (the scenario's)
    checks = (
        lambda: check_sorted(routes, root, 0.0, route_steps),
        lambda: scan_route_file(routes, routes.read_bytes(), 0.0, route_steps),
    )
    assert not marked(routes.read_bytes())  # (the scenario scans it)
    for check in checks:
        if not dropped:
            check()
            continue
        with pytest.raises(ConfigError, match=f"'{dropped[0]}' .* follows"):
            check()
