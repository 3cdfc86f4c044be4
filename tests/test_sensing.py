"""The sensing reach (bridge.sumo.sensing): which of SUMO's bodies the learners sense.

Every expectation is computed here, independently of the code under test: the bodies'
positions and sizes by plain libsumo getters on the same simulation, their distance to
the driving square by hand, the default reach from the cut-off's per-pair bounds
(bridge.model.neighbours.pair_bounds).
"""

import json
import math
import subprocess
import sys
from pathlib import Path

import libsumo
import numpy as np
import pyarrow.parquet as pq
import pytest

from bridge.cli import main
from bridge.core.errors import ConfigError
from bridge.model.contacts import PERSON_PREFIX
from bridge.model.neighbours import pair_bounds
from bridge.sim.coupling import Coupling
from bridge.sumo.backend import SumoBackend
from bridge.sumo.scenario import load_scenario, resolve
from bridge.sumo.sensing import near

ROOT = Path(__file__).resolve().parents[1]
SIDE = 100.0  # the driving square [0, 100] m x [0, 100] m; the road runs along y = 50 m

ADD = """<additional>
    <vType id="car" vClass="passenger" length="5.2" width="2.8" maxSpeed="0.4"/>
    <vType id="long" vClass="passenger" length="9.5" width="2.5" maxSpeed="0.4"/>
    <vType id="bus" vClass="bus" length="12" width="2.5" maxSpeed="0.4"/>
    <vType id="autonomous" length="5.2" width="2.8" maxSpeed="0.2">
        <param key="bridge.lambda1" value="1e6"/>
        <param key="bridge.lambda2" value="1e6"/>
    </vType>
    <poly id="driving" type="bridge.driving" shape="0,0 100,0 100,100 0,100"/>
</additional>
"""
#: cars along the road (x = -50 .. 150 m): 45 m and 5 m west of the square, inside it,
#: 10 m and 45 m east of it (a car's position is its front bumper); persons walking west
#: from 38 m and 30 m east of it, and from inside it; a bus inside it carrying a passenger
#: (who SUMO shows at the bus's position)
ROUTES = """<routes>
    <route id="depot" edges="depot"/>
    <route id="east" edges="road_east"/>
    <route id="west" edges="road_west"/>
    <vehicle id="far_w" type="car" route="east" depart="0" departPos="5"/>
    <vehicle id="near_w" type="long" route="east" depart="0" departPos="45"/>
    <vehicle id="inside" type="car" route="east" depart="0" departPos="100"/>
    <vehicle id="near_e" type="car" route="west" depart="0" departPos="40"/>
    <vehicle id="far_e" type="car" route="west" depart="0" departPos="5"/>
    <vehicle id="0" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <vehicle id="1" type="autonomous" route="depot" depart="0" departSpeed="0" departPos="free"/>
    <person id="p_far" depart="0" departPos="12"><walk edges="road_west" arrivalPos="99"/></person>
    <person id="far_w" depart="0" departPos="20"><walk edges="road_west" arrivalPos="99"/></person>
    <person id="p_near" depart="0" departPos="55"><walk edges="road_west" arrivalPos="99"/></person>
    <vehicle id="bus" type="bus" route="east" depart="triggered" departPos="60"/>
    <person id="rider" depart="0"><ride from="road_east" to="road_east" lines="bus"/></person>
</routes>
"""
CFG = f"""<configuration>
    <input>
        <net-file value="{ROOT / "nets" / "crossing.net.xml"}"/>
        <route-files value="near.rou.xml"/>
        <additional-files value="near.add.xml"/>
    </input>
    <time><begin value="0"/><end value="30"/><step-length value="0.1"/></time>
    <processing><time-to-teleport value="-1"/></processing>
    <report><no-warnings value="true"/><no-step-log value="true"/></report>
</configuration>
"""


@pytest.fixture(scope="module")
def scenario(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("sensing")
    (folder / "near.add.xml").write_text(ADD)
    (folder / "near.rou.xml").write_text(ROUTES)
    cfg = folder / "near.sumocfg"
    cfg.write_text(CFG)
    return cfg


def square_distance(x: float, y: float) -> float:
    """Distance (m) from (x, y) to the driving square (0 inside)."""
    return math.hypot(max(0.0, -x, x - SIDE), max(0.0, -y, y - SIDE))


def expected(reach: float | None) -> dict[str, tuple[float, float]]:
    """What SUMO shows now, by plain getters: sensed id -> (length, width) m, every SUMO
    vehicle and person within ``reach`` of the square (None: all); a person riding a
    vehicle is none of them (its vehicle is)."""
    out = {}
    for vid in libsumo.vehicle.getIDList():
        if libsumo.vehicle.getTypeID(vid) == "autonomous":
            continue
        x, y = libsumo.vehicle.getPosition(vid)
        if reach is None or square_distance(x, y) <= reach:
            out[vid] = (libsumo.vehicle.getLength(vid), libsumo.vehicle.getWidth(vid))
    for pid in libsumo.person.getIDList():
        if libsumo.person.getVehicle(pid):
            continue
        x, y = libsumo.person.getPosition(pid)
        if reach is None or square_distance(x, y) <= reach:
            size = (libsumo.person.getLength(pid), libsumo.person.getWidth(pid))
            out[PERSON_PREFIX + pid] = size
    return out


def sensed_each_step(cfg: Path, sets: list[str], steps: int = 40):
    """``[(sensed id -> (length, width) m, expected(reach))]`` after each step of a run."""
    run = resolve(load_scenario(cfg), sets)
    backend = SumoBackend(run)
    frames = []
    try:
        coupling = Coupling(backend, run.config)
        for _ in range(steps):
            coupling.step()
            s = backend.read().sensed
            metres = run.scale.metres
            got = {
                str(i): (float(a) * metres, float(b) * metres)
                for i, a, b in zip(s.ids, s.length, s.width, strict=True)
            }
            frames.append((got, expected(run.sense_m)))
    finally:
        backend.close()
    return run, frames


def test_bodies_within_reach_are_sensed_and_beyond_are_not(scenario):
    run, frames = sensed_each_step(scenario, ["sense=20"])
    assert run.sense_m == 20.0
    for got, want in frames:
        assert set(got) == set(want)
        for i, (length, width) in want.items():  # sizes: per body, by getters
            assert got[i] == pytest.approx((length, width), rel=1e-12)
    last = frames[-1][0]
    assert {"near_w", "inside", "near_e"} <= set(last)
    assert not {"far_w", "far_e"} & set(last)


def test_the_summary_counts_the_bodies_that_came_within_reach_apart_from_all_that_departed(
    scenario,
):
    run = resolve(load_scenario(scenario), ["sense=20"])
    backend = SumoBackend(run)
    try:
        coupling = Coupling(backend, run.config)
        ever = set(expected(run.sense_m))  # the state the first step reads
        for _ in range(40):
            coupling.step()
            backend.read()
            ever |= set(expected(run.sense_m))
        report = backend.end_report()
    finally:
        backend.close()
    persons = {i for i in ever if i.startswith(PERSON_PREFIX)}
    assert report["departed"] == {"vehicles": 6, "persons": 4}
    assert report["sensed"] == {"vehicles": len(ever - persons), "persons": len(persons)}
    assert report["sensed"]["vehicles"] < 6  # far_w and far_e never come within 20 m
    assert report["sensed"]["persons"] < 3  # nor p_far and far_w; the rider is never sensed


def test_persons_within_reach_are_sensed(scenario):
    _, frames = sensed_each_step(scenario, ["sense=20"])
    for got, want in frames:
        assert {i for i in got if i.startswith(PERSON_PREFIX)} == {
            i for i in want if i.startswith(PERSON_PREFIX)
        }
    last = frames[-1][0]
    assert PERSON_PREFIX + "p_near" in last  # (a person may share a vehicle's id: far_w)
    assert PERSON_PREFIX + "p_far" not in last and PERSON_PREFIX + "far_w" not in last


@pytest.mark.parametrize("reach", ["sense=20", "sense=all"])
def test_a_passenger_is_not_sensed_its_vehicle_is(scenario, reach):
    # SUMO shows the rider at the bus's position all run long (checked here by getters)
    _, frames = sensed_each_step(scenario, [reach])
    for got, want in frames:
        assert "bus" in got and PERSON_PREFIX + "rider" not in got
        assert set(got) == set(want)
    run = resolve(load_scenario(scenario), [reach])
    backend = SumoBackend(run)
    try:
        Coupling(backend, run.config).step()
        assert libsumo.person.getVehicle("rider") == "bus"
        assert libsumo.person.getPosition("rider") == libsumo.vehicle.getPosition("bus")
    finally:
        backend.close()


def test_sense_all_senses_every_body(scenario):
    run, frames = sensed_each_step(scenario, ["sense=all"])
    assert run.sense_m is None
    for got, want in frames:
        assert set(got) == set(want)
    assert {"far_w", "far_e", PERSON_PREFIX + "p_far", PERSON_PREFIX + "far_w"} <= set(
        frames[-1][0]
    )


def test_a_wide_reach_senses_what_all_senses_in_the_same_order(scenario):
    """Beyond every body the reach reads what ``all`` reads, in the same order (the
    order of departure): the model's sums, and so the outputs, are the same bits."""
    _, wide = sensed_each_step(scenario, ["sense=1000"], steps=10)
    _, every = sensed_each_step(scenario, ["sense=all"], steps=10)
    for (a, _), (b, _) in zip(wide, every, strict=True):
        assert list(a) == list(b) and a == b


def test_default_reach_is_where_one_body_meets_the_cut_off_bound(scenario):
    run = resolve(load_scenario(scenario), [])
    model, scale = run.config.model, run.scale
    dv = 1.0 + 13.89 / 0.2  # v_max + a 50 km/h body, model units (one unit per step: 0.2 m/s)
    reach = run.sense_m / scale.metres
    bound = pair_bounds(reach, model.lambda1, model.lambda2, dv)
    assert max(bound["phi1"], bound["phi2"]) == pytest.approx(1e-3, rel=1e-9)
    assert run.sense_m == pytest.approx(0.02 * (1e6 * dv / 1e-3) ** (1 / 3), rel=1e-12)
    # with a cut-off rc nothing beyond rc + eps dv_max ever counts
    cut = resolve(load_scenario(scenario), ["cutoff=500"])
    assert cut.sense_m == pytest.approx(0.02 * (500 + dv), rel=1e-12)
    # a person kind felt more strongly is sensed from farther (its own bound); a wall
    # kind is no SUMO body and changes nothing
    person = resolve(load_scenario(scenario), ["person_lambda2=8e6", "person_extent=50"])
    far = 50 + (8e6 * dv / 1e-3) ** (1 / 3)
    assert person.sense_m == pytest.approx(0.02 * far, rel=1e-12)
    wall = resolve(load_scenario(scenario), ["wall_lambda1=8e6"])
    assert wall.sense_m == run.sense_m


@pytest.mark.parametrize("value", ["abc", "-3", "inf", "nan"])
def test_a_bad_reach_is_one_config_error(scenario, value):
    with pytest.raises(ConfigError) as e:
        resolve(load_scenario(scenario), [f"sense={value}"])
    assert "sense" in str(e.value) and "\n" not in str(e.value)


def test_cli_refuses_a_bad_reach_and_records_the_one_used(scenario, tmp_path):
    argv = [sys.executable, "-m", "bridge", "run", str(scenario), "--steps", "3", "--quiet"]
    bad = subprocess.run([*argv, "--set", "sense=far", "--out", str(tmp_path / "bad")],
                         capture_output=True, text=True)  # fmt: skip
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1, bad.stderr
    assert "sense" in bad.stderr and not (tmp_path / "bad").exists()
    ok = subprocess.run([*argv, "--set", "sense=12.5", "--out", str(tmp_path / "ok")],
                        capture_output=True, text=True)  # fmt: skip
    assert ok.returncode == 0, ok.stderr
    assert json.loads((tmp_path / "ok" / "summary.json").read_text())["sense_m"] == 12.5


def test_reach_region_against_hand_geometry():
    """The region test itself on a square, points drawn around it."""
    rng = np.random.default_rng(1)
    pts = rng.uniform(-60.0, 160.0, (5000, 2))
    want = np.array([square_distance(x, y) <= 25.0 for x, y in pts])
    assert (near(pts, ((0, 0), (100, 0), (100, 100), (0, 100)), 25.0) == want).all()


@pytest.mark.parametrize("radius", ["30", "all"])
def test_the_fcd_is_sumos_own_rows_of_the_learners_and_the_bodies_they_sensed(
    scenario, tmp_path, radius
):
    """The bridge's fcd.parquet holds exactly SUMO's own FCD rows (the whole run's,
    asked of SUMO with ``-- --fcd-output``, Parquet: full precision) of the learners and
    of the bodies within the reach (20 m of the square) and ``--fcd-radius`` of a
    learner, from the learners' spawns on (not their departure frame, t = 0), with
    SUMO's values, types and column types; persons as SUMO writes them (their own id,
    their type)."""
    out, city = tmp_path / "run", tmp_path / "city.parquet"
    argv = ["run", str(scenario), "--steps", "60", "--set", "sense=20", "--fcd-radius", radius]
    assert main([*argv, "--quiet", "--out", str(out), "--", "--fcd-output", str(city)]) == 0
    got, whole = pq.read_table(out / "fcd.parquet"), pq.read_table(city)
    assert [(f.name, f.type) for f in got.schema] == [
        (f.name, whole.schema.field(f.name).type) for f in got.schema
    ]
    got, whole = got.to_pandas(), whole.to_pandas()
    whole = whole[whole["vehicle_id"].notna() & (whole["timestep_time"] > 0.05)]
    # SUMO writes the bus's passenger as a person at the bus's position; no body sensed
    rider = (whole["vehicle_id"] == "rider").to_numpy()
    assert rider.any() and "bus" in set(whole["vehicle_id"])
    whole = whole[~rider]
    learner = (whole["vehicle_type"] == "autonomous").to_numpy()
    xy = whole[["vehicle_x", "vehicle_y"]].to_numpy()
    sensed = np.array([square_distance(x, y) <= 20.0 for x, y in xy]) & ~learner
    keep = learner | sensed
    if radius != "all":
        t = whole["timestep_time"].to_numpy()
        for k in np.flatnonzero(sensed):
            mates = xy[learner & (t == t[k])]
            keep[k] = bool((np.hypot(*(mates - xy[k]).T) <= float(radius)).any())
    key = ["timestep_time", "vehicle_id", "vehicle_type"]
    cols = key + ["vehicle_x", "vehicle_y", "vehicle_angle", "vehicle_speed"]
    got = got[cols].sort_values(key).reset_index(drop=True)
    want = whole[keep][cols].sort_values(key).reset_index(drop=True)
    assert got.equals(want)
    assert sorted(got["timestep_time"].unique())[:2] == [0.1, 0.2]
    ids = set(got["vehicle_id"])
    assert {"p_near", "inside"} <= ids and "far_e" not in ids  # a person, a car; beyond reach
    assert bool(keep.sum() < (learner | sensed).sum()) is (radius != "all")
