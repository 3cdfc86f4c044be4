"""No learner is lost silently (bridge/sumo/losses.py): a learner SUMO's collision handling
or --time-to-teleport takes off the road is restored, and every such event is reported
(summary.json, the printed summary, a warning on stderr); learners off the road report none.

The scenario is built here from SUMO's own tools: a 200 m tram track that is a
bidirectional edge (``--railway.topology.all-bidi``) open to cars too, as city streets
with trams are, and a tram on it. Plain libsumo, run on the same files with a vehicle
moved as the bridge moves a learner, shows what SUMO does to it without the bridge.
"""

import json
import re
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import sumo

import bridge.sumo.backend as sumo_module
from bridge.cli import main
from bridge.sim.recording import loss_lines
from bridge.sumo.losses import reason_of
from bridge.sumo.reading import with_held

libsumo = sumo_module.libsumo
CRUISE = 0.5636  # the straight policy's speed, x v_max (here 1 unit = 1 m per 0.1 s step)

NODES = """<nodes>
    <node id="a" x="0" y="0"/><node id="b" x="200" y="0"/>
    <node id="f1" x="-100" y="-100"/><node id="f2" x="-100" y="100"/>
    <node id="f3" x="300" y="100"/>
</nodes>"""
# the frame edges only widen the net's boundary around the driving polygon
EDGES = """<edges>
    <edge id="track" from="a" to="b" numLanes="1" speed="13.89" allow="tram"
          spreadType="center"/>
    <edge id="frame" from="f1" to="f2" numLanes="1" speed="13.89"/>
    <edge id="frame2" from="f2" to="f3" numLanes="1" speed="13.89"/>
</edges>"""
# 1 model unit = maxSpeed x step-length = 10 m/s x 0.1 s = 1 m
ADDITIONAL = """<additional>
    <vType id="tramT" vClass="tram" length="20" width="2.4"/>
    <vType id="autonomous" length="5" width="1.8" maxSpeed="10">
        <param key="bridge.arrival_radius" value="3"/>
    </vType>
    <poly id="driving" type="bridge.driving" shape="0,-20 200,-20 200,20 0,20"/>
</additional>"""
CONFIG = """<configuration>
    <input><net-file value="t.net.xml"/><route-files value="t.rou.xml"/>
        <additional-files value="t.add.xml"/></input>
    <time><begin value="0"/><step-length value="0.1"/></time>
    <report><no-warnings value="true"/><no-step-log value="true"/></report>
</configuration>"""


def learner(vid: str, start: str, goal: str, on_arrival: str = "leave") -> str:
    return (
        f'    <vehicle id="{vid}" type="autonomous" route="frame" depart="0">\n'
        f'        <param key="bridge.start" value="{start}"/>\n'
        '        <param key="bridge.heading" value="-1,0"/>\n'
        f'        <param key="bridge.goals" value="{goal}"/>\n'
        f'        <param key="bridge.on_arrival" value="{on_arrival}"/>\n'
        "    </vehicle>"
    )


def scenario(tmp_path: Path, learners: str, cars: str = "", name: str = "scn") -> Path:
    """The tram track scenario with ``learners`` (and ``cars``: route-file lines); returns
    the cfg."""
    d = tmp_path / name
    d.mkdir()
    (d / "t.nod.xml").write_text(NODES)
    (d / "t.edg.xml").write_text(EDGES)
    netconvert = Path(sumo.SUMO_HOME) / "bin" / "netconvert"
    args = ["-n", "t.nod.xml", "-e", "t.edg.xml", "-o", "t.net.xml", "--no-warnings"]
    args += ["--offset.disable-normalization", "--railway.topology.all-bidi"]
    subprocess.run([str(netconvert), *args], cwd=d, check=True, capture_output=True)
    net = (d / "t.net.xml").read_text()
    assert 'bidi="-track"' in net  # a bidirectional edge
    (d / "t.net.xml").write_text(net.replace('allow="tram"', 'allow="tram passenger"'))
    (d / "t.add.xml").write_text(ADDITIONAL)
    (d / "t.rou.xml").write_text(
        '<routes>\n    <route id="frame" edges="frame"/>\n    <route id="east" edges="track"/>\n'
        f"{learners}\n"
        '    <flow id="tram" type="tramT" route="east" begin="0" period="40" number="2" '
        f'departSpeed="max"/>\n{cars}</routes>\n'
    )
    (d / "t.sumocfg").write_text(CONFIG)
    return d / "t.sumocfg"


def plain_sumo(cfg: Path, path, steps: int, extra=()) -> list[tuple]:
    """Plain libsumo on the scenario's net and trams, with one vehicle ``probe`` of the
    learners' type moved as the bridge moves a learner (``moveToXY`` off-road mode and
    ``setSpeed`` every step, speed mode 0) along ``path(step) -> (x, y, angle, speed)``:
    ``(step, teleported, removed, collisions)`` of each step SUMO teleported or removed
    it, until it is gone."""
    d = cfg.parent
    routes = d / "probe.rou.xml"
    routes.write_text(
        '<routes>\n    <route id="frame" edges="frame"/>\n    <route id="east" edges="track"/>\n'
        '    <vehicle id="probe" type="autonomous" route="frame" depart="0" departSpeed="0"/>\n'
        '    <flow id="tram" type="tramT" route="east" begin="0" period="40" number="2" '
        'departSpeed="max"/>\n</routes>\n'
    )
    args = ["sumo", "-n", str(d / "t.net.xml"), "-a", str(d / "t.add.xml"), "-r", str(routes)]
    libsumo.start([*args, "--step-length", "0.1", "--no-warnings", "--no-step-log", *extra])
    events = []
    try:
        libsumo.simulationStep()  # departs on the frame edge (never moved before: SUMO.md)
        libsumo.vehicle.setSpeedMode("probe", 0)
        for k in range(steps):
            x, y, angle, speed = path(k)
            libsumo.vehicle.moveToXY("probe", "", -1, x, y, angle, 2)
            libsumo.vehicle.setSpeed("probe", speed)
            libsumo.simulationStep()
            sim = libsumo.simulation
            tele = "probe" in sim.getStartingTeleportIDList()
            gone = "probe" in sim.getArrivedIDList()
            if tele or gone:
                hits = [(c.collider, c.victim, c.type) for c in sim.getCollisions()]
                events.append((k, tele, gone, hits))
            if "probe" not in libsumo.vehicle.getIDList():
                break
        libsumo.simulationStep()  # (empties libsumo's remote-control map before close)
    finally:
        libsumo.close()
    return events


def run(cfg: Path, out: Path, steps: int, extra=()) -> tuple[int, dict]:
    code = main(
        ["run", str(cfg), "--steps", str(steps), "--out", str(out)]
        + ["--set", "policy=straight", *extra]
    )
    return code, json.loads((out / "summary.json").read_text())


def test_a_learner_sumo_teleports_after_a_collision_is_restored_and_reported(tmp_path, capsys):
    """A learner driving along the tram track into the tram: SUMO teleports it ("frontal
    collision", the learner on the bidi edge's other direction is the collider) and, the
    teleport being past the end of its one-edge route, removes it. The bridge keeps it:
    it is in the trace at every step, and the event is reported with SUMO's reason."""
    cfg = scenario(tmp_path, learner("on_track", "150,0", "5,0"))
    speed = CRUISE * 10.0  # m/s

    def west(k):
        # the front bumper where the bridge has it at the same SUMO time: the straight
        # policy drives the centre from 150 m; plain SUMO's step k is the bridge's k - 1
        return 150.0 - 2.5 - speed * 0.1 * k, 0.0, 270.0, speed

    plain = plain_sumo(cfg, west, 200)
    assert plain, "plain SUMO does not remove the learner: the scenario tests nothing"
    k, tele, gone, hits = plain[0]
    assert tele and gone and ("probe", "tram.0", "frontal") in hits  # lost to SUMO
    out = tmp_path / "out"
    code, s = run(cfg, out, 150)
    assert code == 0 and s["status"] == "completed"
    assert s["lost_learners"] == 1 and s["restored_learners"] == 1
    assert s["message"].startswith("SUMO teleported, removed or refused 1 learner")
    first = s["learner_losses"][0]
    assert first["id"] == "on_track" and first["kind"] == "collision"
    assert first["with"] == "tram.0" and first["collision_type"] == "frontal"
    assert "frontal collision with 'tram.0'" in first["reason"]
    assert abs(first["step"] - (k - 1)) <= 2  # where plain SUMO lost it
    trace = pd.read_parquet(out / "trace.parquet")
    steps = trace.loc[trace["id"] == "on_track", "step"].to_numpy()
    assert np.array_equal(steps, np.arange(150))  # never lost to the model
    assert s["learners"] == 1 and s["learners_at_end"] == 1
    printed = capsys.readouterr()
    row = next(line for line in printed.out.splitlines() if "after a collision" in line)
    assert "on_track at step" in row and "frontal collision with 'tram.0'" in row
    assert "warning: SUMO teleported, removed or refused 1 learner" in printed.out
    assert "bridge: warning: SUMO teleported, removed or refused 1 learner" in printed.err


def test_a_parked_learner_sumo_teleports_for_waiting_is_restored(tmp_path, capsys):
    """A learner that stopped on the track (on-arrival stop) stands there; with
    ``--time-to-teleport 1`` SUMO teleports and removes it after a second. The bridge
    puts it back at its place: SUMO's FCD shows it there at the end."""
    cfg = scenario(tmp_path, learner("parker", "60,0", "50,0", "stop"))
    plain = plain_sumo(cfg, lambda k: (50.0, 0.0, 270.0, 0.0), 100, ["--time-to-teleport", "1"])
    assert plain and plain[0][1] and plain[0][2] and not plain[0][3]  # no collision
    out = tmp_path / "out"
    code, s = run(cfg, out, 120, ["--", "--time-to-teleport", "1"])
    assert code == 0 and s["lost_learners"] == 1
    kinds = {e["kind"] for e in s["learner_losses"]}
    assert kinds == {"teleport"}, s["learner_losses"]
    assert "--time-to-teleport" in s["learner_losses"][0]["reason"]
    fcd = pd.read_parquet(out / "fcd.parquet")
    last = fcd[fcd["timestep_time"] == fcd["timestep_time"].max()]
    row = last[last["vehicle_id"] == "parker"]
    assert len(row) == 1 and abs(row["vehicle_y"].iloc[0]) < 1e-6
    assert abs(row["vehicle_x"].iloc[0] - 50.0) < 3.0  # its parked place (front bumper)
    assert "SUMO teleported (waited longer than --time-to-teleport)" in capsys.readouterr().out


def test_learners_off_the_road_report_no_losses(tmp_path, capsys):
    """Learners 15 m beside the track (captured within (3.2 + 1.8) / 2 m only): SUMO never
    touches them; the run reports no loss and warns of none."""
    cfg = scenario(
        tmp_path, learner("a", "150,15", "5,15") + "\n" + learner("b", "150,-15", "5,-15")
    )
    code, s = run(cfg, tmp_path / "out", 150)
    assert code == 0 and s["status"] == "completed"
    assert s["lost_learners"] == 0 and s["learner_losses"] == [] and s["message"] == ""
    assert s["learners"] == 2 and s["learners_at_end"] == 2
    printed = capsys.readouterr()
    assert "learners lost" in printed.out and "bridge: warning" not in printed.err


def test_a_learner_sumo_never_inserts_is_reported(tmp_path, capsys):
    """Learners 12 km long: the first fills the 10 km depot, and SUMO never inserts the
    second (it is among SUMO's pending vehicles at the end): it is reported as refused."""
    cfg = scenario(
        tmp_path, learner("first", "150,15", "5,15") + "\n" + learner("second", "150,-15", "5,-15")
    )
    add = cfg.parent / "t.add.xml"
    add.write_text(add.read_text().replace('length="5" width="1.8"', 'length="12000" width="1.8"'))
    code, s = run(cfg, tmp_path / "out", 30)
    assert code == 0 and s["never_departed"] == ["second"]  # SUMO's own word
    assert s["lost_learners"] == 1
    (event,) = s["learner_losses"]
    assert event["id"] == "second" and event["kind"] == "refused" and event["step"] == 30
    assert "had not inserted it on the depot" in event["reason"]
    out = capsys.readouterr().out
    assert re.search(
        r"learners SUMO never inserted \(not restored\) +1 \(1 times, 0 back\): second", out
    )


# SUMO's own cars on the far frame edge, 80 m from the polygon: each departs at a random
# position and speed, drawn from the random stream that vehicle.add draws a speed factor
# from when the vType has a speed deviation (measured with plain libsumo)
CARS = """    <vType id="car" speedDev="0.2"/>
    <route id="far" edges="frame2"/>
    <flow id="car" type="car" route="far" begin="0" period="1" number="15"
          departPos="random" departSpeed="random"/>
"""


def test_restoring_a_learner_leaves_sumo_s_random_draws_as_they_were(tmp_path):
    """The learner SUMO removes 12 times is re-added 12 times: SUMO's cars far away still
    depart exactly where and as fast as with the learners off the road (the learning vType
    draws no speed factor: its deviation is set to 0 at start)."""

    def departures(folder: Path) -> dict:
        text = (folder / "trips.xml").read_text()
        rows = re.findall(
            r'<tripinfo id="(car\.\d+)" depart="[^"]*" departLane="[^"]*" '
            r'departPos="([^"]*)" departSpeed="([^"]*)"',
            text,
        )
        return {vid: (pos, speed) for vid, pos, speed in rows}

    lossy = scenario(tmp_path, learner("on_track", "150,0", "5,0"), CARS, "lossy")
    clear = scenario(tmp_path, learner("on_track", "150,15", "5,15"), CARS, "clear")
    got = {}
    for cfg in (lossy, clear):
        trips = ["--", "--tripinfo-output", str(cfg.parent / "trips.xml")]
        trips += ["--tripinfo-output.write-unfinished"]
        code, s = run(cfg, cfg.parent / "out", 150, trips)
        assert code == 0
        got[cfg.parent.name] = (s["lost_learners"], departures(cfg.parent))
    assert got["lossy"][0] == 1 and got["clear"][0] == 0
    assert len(got["clear"][1]) == 15
    assert got["lossy"][1] == got["clear"][1]


# -- the pieces ------------------------------------------------------------------------


def test_reasons_name_sumo_s_collision_and_what_it_did():
    hits = [("car", "other", "collision", "e_0"), ("L", "tram.0", "frontal", "t_0")]
    kind, why, extra = reason_of("L", hits, True, True)
    assert kind == "collision" and extra == {"with": "tram.0", "collision_type": "frontal"}
    said = "frontal collision with 'tram.0' on lane 't_0' (collider); SUMO teleported and"
    assert why == said + " removed it"
    assert reason_of("L", [("car", "L", "junction", "j")], True, False)[1].endswith(
        "(victim); SUMO teleported it"
    )
    assert reason_of("L", [], True, True)[0] == "teleport"
    assert reason_of("L", [], False, True)[0] == "removed"


def test_held_learners_are_read_at_the_state_the_model_gave_them():
    live = (
        ["a", "c"],
        np.array([[1.0, 2.0], [5.0, 6.0]]),
        np.array([10.0, 30.0]),
        np.array([1.0, 3.0]),
    )
    ids, front, angle, speed = with_held(["a", "b", "c"], live, {"b": (3.0, 4.0, 20.0, 2.0)})
    assert ids == ["a", "b", "c"]
    assert np.array_equal(front, [[1, 2], [3, 4], [5, 6]])
    assert np.array_equal(angle, [10, 20, 30]) and np.array_equal(speed, [1, 2, 3])


@pytest.mark.parametrize("restored", [True, False])
def test_the_printed_rows_count_learners_events_and_those_back(restored):
    events = [
        {"id": "x", "step": 3, "kind": "collision", "reason": "r1", "restored": False},
        {"id": "x", "step": 5, "kind": "collision", "reason": "r2", "restored": restored},
        {"id": "y", "step": 9, "kind": "refused", "reason": "r3", "restored": False},
    ]
    rows = dict(loss_lines(events))
    assert rows["learners SUMO teleported or removed after a collision"] == (
        f"1 (2 times, {int(restored)} back): x at step 3: r1"
    )
    assert (
        rows["learners SUMO never inserted (not restored)"]
        == "1 (1 times, 0 back): y at step 9: r3"
    )
