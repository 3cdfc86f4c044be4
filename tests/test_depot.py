"""The hidden depot: any net works, and learners that stay off the road leave SUMO's own
traffic exactly as it is without them.

The scenario is generated here, as a user would make one: a 4 x 4 traffic-light grid
with sidewalks from netgenerate, cars and pedestrians from randomTrips.py, a plaza
polygon inside one block and a learning vType whose vehicles are ordinary trips on the
grid (no depot anywhere).
"""

import json
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from bridge.cli import main
from bridge.sumo import depot
from bridge.sumo.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def random_trips() -> Path:
    import sumo  # the eclipse-sumo wheel

    return Path(sumo.SUMO_HOME) / "tools" / "randomTrips.py"


LEARNERS = """<?xml version="1.0" encoding="UTF-8"?>
<routes>
    <!-- left at SUMO's default speedDev: the bridge must keep it from drawing random numbers -->
    <vType id="learner" maxSpeed="10" length="5" width="1.8">
        <param key="bridge.lambda1" value="213"/>
        <param key="bridge.lambda2" value="213"/>
        <param key="bridge.inputs" value="log1p"/>
        <param key="bridge.grad_clip" value="1"/>
    </vType>
{trips}
</routes>
"""
PLAZA = """<?xml version="1.0" encoding="UTF-8"?>
<additional>
    <poly id="plaza" type="bridge.driving" color="0,200,0" fill="true"
          shape="120,120 180,120 180,180 120,180"/>
</additional>
"""
CONFIG = """<?xml version="1.0" encoding="UTF-8"?>
<configuration>
    <input>
        <net-file value="grid.net.xml"/>
        <route-files value="{routes}"/>
        <additional-files value="plaza.add.xml"/>
    </input>
    <time><begin value="0"/><end value="{end}"/><step-length value="0.1"/></time>
    <processing><time-to-teleport value="-1"/></processing>
    <random_number><seed value="3"/></random_number>
    <report><no-warnings value="true"/><no-step-log value="true"/></report>
</configuration>
"""


@pytest.fixture(scope="module")
def grid(tmp_path_factory) -> Path:
    """The scenario folder: grid.sumocfg (with learners) and plain.sumocfg (without)."""
    d = tmp_path_factory.mktemp("grid")
    subprocess.run(
        [
            str(BIN / "netgenerate"),
            "--grid",
            "--grid.number",
            "4",
            "--grid.length",
            "100",
            "--sidewalks.guess",
            "--tls.guess",
            "--offset.disable-normalization",
            "-o",
            str(d / "grid.net.xml"),
        ],
        check=True,
        capture_output=True,
    )
    for name, extra in (
        (
            "cars",
            [
                "--seed",
                "1",
                "--period",
                "1.5",
                "--prefix",
                "c",
                "--trip-attributes",
                'departSpeed="max"',
            ],
        ),
        ("peds", ["--seed", "2", "--period", "2", "--pedestrians", "--prefix", "p"]),
    ):
        subprocess.run(
            [
                sys.executable,
                str(random_trips()),
                "-n",
                str(d / "grid.net.xml"),
                "-o",
                str(d / f"{name}.rou.xml"),
                "--end",
                "60",
                "--validate",
                *extra,
            ],
            check=True,
            capture_output=True,
            cwd=d,  # it writes a routes.rou.xml of its own
        )
    # learners as a user would write them: ordinary trips on the grid, at t = 0 and 5 s
    trips = "\n".join(
        f'    <trip id="L{k}" type="learner" depart="{0 if k < 4 else 5}" from="A0A1" to="A1A2"/>'
        for k in range(6)
    )
    (d / "learners.rou.xml").write_text(LEARNERS.format(trips=trips))
    (d / "plaza.add.xml").write_text(PLAZA)
    (d / "grid.sumocfg").write_text(
        CONFIG.format(routes="learners.rou.xml,cars.rou.xml,peds.rou.xml", end=120)
    )
    (d / "plain.sumocfg").write_text(CONFIG.format(routes="cars.rou.xml,peds.rou.xml", end=120))
    return d


def tripinfo(path: Path) -> dict[str, dict]:
    """id -> every attribute SUMO wrote for that vehicle or person (its trip, its walks)."""
    out = {}
    for el in ET.parse(path).getroot():
        if el.tag == "tripinfo":
            out[el.get("id")] = dict(el.attrib)
        elif el.tag == "personinfo":
            out[el.get("id")] = {**el.attrib, "walks": [dict(w.attrib) for w in el]}
    return out


def test_a_generated_grid_without_a_depot_runs_and_leaves_sumo_traffic_untouched(grid, tmp_path):
    """The bridge's run of the grid (learners off-road inside a block) and SUMO alone on
    the same files without the learner file: every car's and pedestrian's tripinfo is
    identical (departure, route length, duration, time loss, waiting time ...).

    Measured while building it: with the learners' speedFactor left to their vType's
    speedDev every trip that ended within the 120 s differs (40 cars, 9 pedestrians);
    with it fixed but the learning vType on Krauss (whose dawdling draws from the lanes'
    shared streams even at sigma 0) two cars' timeLoss differ by 0.01-0.02 s.
    """
    out = tmp_path / "run"
    code = main(
        [
            "run",
            str(grid / "grid.sumocfg"),
            "--quiet",
            "--out",
            str(out),
            "--",
            "--tripinfo-output",
            str(tmp_path / "with.xml"),
        ]
    )
    assert code == 0
    s = json.loads((out / "summary.json").read_text())
    # SUMO's 120 s of 0.1 s, as plain SUMO's: its two steps before the model's, then 1198
    assert s["status"] == "completed" and s["steps_done"] == 1198
    assert s["metrics"]["particle_steps"] >= 6 * 1100  # all six learners learnt
    cars = [e for e in ET.parse(grid / "cars.rou.xml").getroot() if e.tag in ("trip", "vehicle")]
    persons = [e for e in ET.parse(grid / "peds.rou.xml").getroot() if e.tag == "person"]
    assert len(cars) > 30 and len(persons) > 20
    assert s["departed"] == {"vehicles": len(cars), "persons": len(persons)}
    # the learners sense those that come within the reach of their plaza, of every kind
    assert 0 < s["sensed"]["vehicles"] <= len(cars) and 0 < s["sensed"]["persons"] <= len(persons)
    assert s["never_departed"] == []
    subprocess.run(  # plain: the bridge's FCD gives SUMO's vehicles no device
        [
            str(BIN / "sumo"),
            "-c",
            str(grid / "plain.sumocfg"),
            "--tripinfo-output",
            str(tmp_path / "without.xml"),
        ],
        check=True,
        capture_output=True,
    )
    alone = tripinfo(tmp_path / "without.xml")
    with_learners = {
        k: v for k, v in tripinfo(tmp_path / "with.xml").items() if not k.startswith("L")
    }
    assert len(alone) > 40  # most cars and pedestrians arrived within the 120 s
    assert with_learners == alone


def test_learners_speed_factors_draw_nothing(grid):
    """The rewritten learner entries fix speedFactor and the departure on the depot."""
    scn = load_scenario(grid / "grid.sumocfg")
    root = depot.rewrite_learners(ET.parse(grid / "learners.rou.xml").getroot(), {"learner"})
    learners = [el for el in root if el.get("type") == "learner"]
    assert len(learners) == 6 and scn.n_learners == 6
    for el in learners:
        assert el.tag == "vehicle" and el.get("from") is None and el.get("to") is None
        assert (el.get("route"), el.get("speedFactor"), el.get("departSpeed")) == (
            depot.ROUTE_ID,
            "1",
            "0",
        )
    assert root.find("vType").get("id") == "learner"  # everything else is kept


def test_the_depot_lies_outside_net_and_polygon(grid, tmp_path):
    scn = load_scenario(grid / "grid.sumocfg")
    args = depot.sumo_options(scn, tmp_path)
    nets = args[args.index("--net-file") + 1].split(",")
    assert nets[0] == str((grid / "grid.net.xml").resolve()) and len(nets) == 2
    text = Path(nets[1]).read_text()
    assert 'convBoundary="0.00,0.00,300.00,300.00"' in text  # the user's location copied
    y = depot.depot_y(scn.net_boundary, scn.polygon_m)
    assert y == -1000.0
    routes = args[args.index("--route-files") + 1].split(",")
    assert routes[1:] == [str((grid / f"{n}.rou.xml").resolve()) for n in ("cars", "peds")]
    assert Path(routes[0]).parent == tmp_path  # only the learners' file is rewritten


def test_the_depot_reads_again_only_the_files_that_hold_learners(grid, tmp_path, monkeypatch):
    """A city's route files run to megabytes: the scenario's load has read them once, and
    the depot parses again only those it rewrites (the learners' files); the others
    reach SUMO as they are."""
    scn = load_scenario(grid / "grid.sumocfg")
    assert scn.learner_files == {grid / "learners.rou.xml"}  # (plaza.add.xml: no vType)
    parsed = []
    real = depot.parse_xml
    monkeypatch.setattr(depot, "parse_xml", lambda p, what: parsed.append(p) or real(p, what))
    args = depot.sumo_options(scn, tmp_path)
    assert sorted(parsed) == sorted(scn.learner_files)
    routes = args[args.index("--route-files") + 1].split(",")
    assert routes[1:] == [str((grid / f"{n}.rou.xml").resolve()) for n in ("cars", "peds")]


def test_the_depot_net_repeats_the_user_s_net_element(grid, tmp_path):
    """SUMO keeps the <net> attributes of the last net file it loads, and a net's version
    changes how SUMO simulates it (DLR-TS Wildau, a version 1.9 net: with the depot's own
    1.20 every walk took 4-5 s longer than in plain SUMO). The depot net repeats the
    user's <net> attributes, whatever they are."""
    user = tmp_path / "user"
    shutil.copytree(grid, user)
    net = user / "grid.net.xml"
    text = net.read_text()
    head = text[text.index("<net ") : text.index(">", text.index("<net ")) + 1]
    net.write_text(
        text.replace(head, head.replace('version="1.20"', 'version="1.9" walkingareas="true"'))
    )
    want = {k: v for k, v in ET.parse(net).getroot().attrib.items() if not k.startswith("{")}
    assert want["version"] == "1.9" and want["walkingareas"] == "true"
    args = depot.sumo_options(load_scenario(user / "grid.sumocfg"), tmp_path)
    written = args[args.index("--net-file") + 1].split(",")[1]
    assert ET.parse(written).getroot().attrib == want


def test_learning_vtypes_follow_idm_and_outputs_stay_where_they_were(tmp_path):
    root = ET.fromstring(
        '<additional><vType id="learner" sigma="0"><carFollowing-Krauss sigma="0.5"/>'
        '<param key="bridge.eta" value="0.5"/></vType>'
        '<vTypeDistribution id="mix"><vType id="l2"/><vType id="car"/></vTypeDistribution>'
        '<e1Detector id="d" lane="x_0" pos="1" period="60" file="out/det.xml"/></additional>'
    )
    out = depot.rewrite_learners(root, {"learner", "l2"}, tmp_path)
    types = {t.get("id"): t for t in out.iter("vType")}
    assert types["learner"].get("carFollowModel") == "IDM" == types["l2"].get("carFollowModel")
    assert types["car"].get("carFollowModel") is None  # SUMO's own traffic untouched
    assert [c.tag for c in types["learner"]] == ["param", "param"]
    # out of SUMO's tripinfo and statistics, no FCD device (the bridge writes the FCD);
    # SUMO's own types untouched
    assert [p.get("key") for p in types["l2"].iter("param")] == ["has.tripinfo.device"]
    assert types["learner"].find("param[@key='has.tripinfo.device']").get("value") == "false"
    assert types["car"].find("param") is None
    assert out.find("e1Detector").get("file") == str((tmp_path / "out" / "det.xml").resolve())
    assert depot.has_learners(root, {"l2"}) and not depot.has_learners(root, {"other"})
    # each learning vType's depot twin follows it at the top level (out of the
    # distribution, whose draws it must not join): the same vType, never teleported
    top = [(el.tag, el.get("id")) for el in out]
    assert top == [
        ("vType", "learner"),
        ("vType", "bridge.depot.learner"),
        ("vTypeDistribution", "mix"),
        ("vType", "bridge.depot.l2"),
        ("e1Detector", "d"),
    ]
    for name in ("learner", "l2"):
        twin, own = out.find(f"vType[@id='bridge.depot.{name}']"), types[name]
        assert twin.get("timeToTeleport") == "-1" and own.get("timeToTeleport") is None
        assert {k: v for k, v in twin.attrib.items() if k not in ("id", "timeToTeleport")} == {
            k: v for k, v in own.attrib.items() if k != "id"
        }
        assert [p.attrib for p in twin] == [p.attrib for p in own]
    assert len(out.find("vTypeDistribution")) == 2
