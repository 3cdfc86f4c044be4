"""Learners that depart at their own times, flows with a layout, on-arrival ``stop``:
in SUMO (``bridge run``) and replayed by the standalone world (``bridge kinematic
--scenario``) from the same files, with the same trajectories."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from test_scenario import copy_scenario

from bridge.cli import main
from bridge.sumo.scenario import load_scenario, scenario_departures

VEHICLE = (
    '<vehicle id="{id}" type="autonomous" route="depot" depart="{depart}" '
    'departSpeed="0" departPos="free">{params}</vehicle>'
)
FLOW = (
    '<flow id="{id}" type="autonomous" route="depot" {attrs} departSpeed="0" '
    'departPos="free">{params}</flow>'
)


def layout(start, heading, goals, on_arrival="redraw") -> str:
    pairs = (("start", start), ("heading", heading), ("goals", goals), ("on_arrival", on_arrival))
    return "".join(f'<param key="bridge.{k}" value="{v}"/>' for k, v in pairs)


def scenario(tmp_path: Path, *entries: str) -> Path:
    """head-on's world (5000-unit square, 1 unit = 0.02 m, step 0.1 s) with these
    learners as its route file."""
    cfg = copy_scenario(tmp_path, "head-on")
    body = "\n    ".join(entries)
    (cfg.parent / "head-on.rou.xml").write_text(
        f'<routes>\n    <route id="depot" edges="depot"/>\n    {body}\n</routes>\n'
    )
    return cfg


def both(cfg: Path, tmp_path: Path, steps: int) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``bridge run`` and ``bridge kinematic --scenario`` of ``cfg``: their traces, after
    checking that they are the same run (ids and steps equal, positions and velocities
    within 1e-6 relative, the destinations and invariants alike)."""
    s_out, k_out = tmp_path / "sumo", tmp_path / "kin"
    flags = ["--steps", str(steps), "--quiet"]
    assert main(["run", str(cfg), *flags, "--out", str(s_out)]) == 0
    assert main(["kinematic", "--scenario", str(cfg), *flags, "--out", str(k_out)]) == 0
    a = pd.read_parquet(s_out / "trace.parquet")
    b = pd.read_parquet(k_out / "trace.parquet")
    assert len(a) == len(b)
    assert (a["step"].to_numpy() == b["step"].to_numpy()).all()
    assert (a["id"].to_numpy() == b["id"].to_numpy()).all()
    assert np.array_equal(a[["dest_x", "dest_y"]].to_numpy(), b[["dest_x", "dest_y"]].to_numpy())
    cols = ["x", "y", "vx", "vy", "phi1", "phi2", "phi3", "phi4"]
    x, y = a[cols].to_numpy(), b[cols].to_numpy()
    rel = np.abs(x - y) / np.maximum(np.abs(y), 1.0)
    assert rel.max() < 1e-6, rel.max()
    s = json.loads((s_out / "summary.json").read_text())["metrics"]
    k = json.loads((k_out / "summary.json").read_text())["metrics"]
    assert s["arrivals"] == k["arrivals"]
    return a, b


def first_rows(t: pd.DataFrame) -> pd.DataFrame:
    return t.groupby("id").head(1).set_index("id")


def test_learners_departing_at_different_times_enter_at_their_starts(tmp_path):
    """Two learners depart at 0 s and 5 s: each appears at its start with its heading at
    its departure step (0, 50), drives to its goals in order and leaves after the last; the
    standalone world replays the same run."""
    cfg = scenario(
        tmp_path,
        VEHICLE.format(
            id="a", depart="0", params=layout("2000,2500", "1,0", "2250,2500 2250,2800", "leave")
        ),
        VEHICLE.format(id="b", depart="5", params=layout("3000,2000", "0,1", "3000,2250", "leave")),
    )
    a, _ = both(cfg, tmp_path, 900)
    first = first_rows(a)
    assert first.loc["a", "step"] == 0 and first.loc["b", "step"] == 50
    assert first.loc["a", ["x", "y", "hx", "hy"]].tolist() == pytest.approx([2000, 2500, 1, 0])
    assert first.loc["b", ["x", "y", "hx", "hy"]].tolist() == pytest.approx([3000, 2000, 0, 1])
    assert first.loc["b", ["vx", "vy"]].tolist() == [0.0, 0.0]  # at rest, as placed
    goals = {
        i: t[["dest_x", "dest_y"]].drop_duplicates().to_numpy().tolist() for i, t in a.groupby("id")
    }
    assert goals == {"a": [[2250, 2500], [2250, 2800]], "b": [[3000, 2250]]}
    assert a[a["arrived"]]["id"].value_counts().to_dict() == {"a": 2, "b": 1}
    for i in ("a", "b"):  # left after its last goal: its last row is its arrival
        assert a[a["id"] == i]["arrived"].iloc[-1]


def test_a_flow_s_vehicles_share_its_layout_and_wait_for_a_free_start(tmp_path):
    """A flow of three learners with one layout (begin 1.5 s, every 3 s): the first enters
    at its departure step (15) at the start; the next ones wait on the depot while a body
    is within the spawn clearance (260) of the start, and enter the step it is free; the
    same in both backends, with a vehicle departing at 5 s among them."""
    cfg = scenario(
        tmp_path,
        VEHICLE.format(id="a", depart="0", params=layout("1500,1500", "1,0", "1700,1500")),
        FLOW.format(
            id="f",
            attrs='begin="1.5" period="3" number="3"',
            params=layout("2500,2500", "1,0", "3500,2500", "leave"),
        ),
        VEHICLE.format(id="b", depart="5", params=layout("2500,3500", "0,-1", "2500,3300")),
    )
    a, _ = both(cfg, tmp_path, 700)
    first = first_rows(a)
    assert (first.loc["a", "step"], first.loc["f.0", "step"], first.loc["b", "step"]) == (0, 15, 50)
    assert set(first.index) == {"a", "b", "f.0", "f.1"}  # f.2 still waits at step 700
    for out in ("sumo", "kin"):  # and the summary says so
        s = json.loads((tmp_path / out / "summary.json").read_text())
        assert s["metrics"]["waiting_for_start"] == ["f.2"]
    for i in ("f.0", "f.1"):
        assert first.loc[i, ["x", "y", "hx", "hy"]].tolist() == pytest.approx([2500, 2500, 1, 0])
    enter = first.loc["f.1", "step"]
    assert enter > 45  # it departed at 4.5 s and waited
    f0 = a[a["id"] == "f.0"].set_index("step")
    gap = np.hypot(f0["x"] - 2500, f0["y"] - 2500)  # f.0's distance from the start
    # f.1 is admitted after the move of step enter - 1, the first to end >= 260 away
    r_next = f0[["x", "y"]].to_numpy() + f0[["vx", "vy"]].to_numpy()  # eps = 1
    moved = pd.Series(np.hypot(*(r_next - [2500, 2500]).T), index=f0.index)
    assert moved.loc[enter - 1] >= 260 > moved.loc[enter - 2] and gap.loc[enter] >= 260


def test_stop_parks_a_learner_as_an_obstacle_in_both_backends(tmp_path):
    """``on_arrival=stop``: the learner stays where it arrived, at rest, sensed by the
    others; bridge run and bridge kinematic --scenario give the same run (the invariants
    of the learner driving past it included), and SUMO holds it still."""
    cfg = scenario(
        tmp_path,
        VEHICLE.format(id="p", depart="0", params=layout("2000,2500", "1,0", "2300,2500", "stop")),
        VEHICLE.format(id="q", depart="0", params=layout("2350,2000", "0,1", "2350,3200")),
    )
    steps = 900
    a, _ = both(cfg, tmp_path, steps)
    p = a[a["id"] == "p"]
    assert p["arrived"].iloc[-1] and p["step"].iloc[-1] < 500  # parked: no longer driven
    parked_at = p["step"].iloc[-1] + 1
    q = a[a["id"] == "q"]
    assert q["step"].iloc[-1] == steps - 1  # q drives on towards it
    assert q["phi1"].iloc[-1] > 10 * q["phi1"].iloc[0]  # p, the only other body, sensed
    fcd = pd.read_parquet(tmp_path / "sumo" / "fcd.parquet")
    held = fcd[(fcd["vehicle_id"] == "p") & (fcd["timestep_time"] > (parked_at + 3) * 0.1)]
    assert len(held) > 300  # still in SUMO, every step to the end
    assert (held["vehicle_speed"] == 0).all()
    assert np.ptp(held["vehicle_x"]) < 1e-9 and np.ptp(held["vehicle_y"]) < 1e-9
    last = p.iloc[-1]  # where it arrived: its last move's end, within the arrival radius
    end = np.array([last["x"] + last["vx"], last["y"] + last["vy"]])
    assert np.hypot(*(end - [2300, 2500])) <= 130


# What SUMO 1.28 does (measured with libsumo on these forms): the first step at which each
# vehicle is in the trace (step 0.1 s, begin 0).
MEASURED = [
    ('begin="0" end="2" period="0.5"', [0, 5, 10, 15]),
    ('begin="1.05" end="2" period="0.3"', [11, 14, 17, 20]),
    ('begin="0" end="2" number="3"', [0, 7, 14]),
    ('begin="0" number="3" period="0.7"', [0, 7, 14]),
    ('begin="0" end="3" vehsPerHour="3600"', [0, 10, 20]),
    ('begin="0" end="2" perHour="7200"', [0, 5, 10, 15]),
]


def entries(cfg: Path, steps: int = 100) -> list[tuple[int, str]]:
    """``(first step, id)`` of every learner of ``cfg`` entering before ``steps``."""
    d = scenario_departures(load_scenario(cfg))
    return [(k, i) for k in range(steps) for i, _ in d.due(k)]


@pytest.mark.parametrize("attrs, steps", MEASURED)
def test_flow_departures_are_sumo_s(tmp_path, attrs, steps):
    cfg = scenario(tmp_path, FLOW.format(id="f", attrs=attrs, params=""))
    assert entries(cfg) == [(k, f"f.{n}") for n, k in enumerate(steps)]


def test_vehicle_departures_off_the_step_grid_round_up(tmp_path):
    departs = (("a", "0.05"), ("c", "0.3"), ("b", "0.31"))
    cfg = scenario(tmp_path, *(VEHICLE.format(id=i, depart=d, params="") for i, d in departs))
    assert entries(cfg) == [(1, "a"), (3, "c"), (4, "b")]  # measured in SUMO: a 1, b 4


@pytest.mark.parametrize("backend", ["kinematic", "sumo"])
def test_resume_keeps_parked_learners_and_departures_to_come(tmp_path, backend):
    """A checkpoint at step 300 holds a parked learner (p, stopped at ~210), a flow
    vehicle waiting for its start (f.1) and a vehicle still to depart (b, at 35 s): the
    resumed run equals the unbroken one (standalone: bit for bit; SUMO: to the unit round
    trip)."""
    cfg = scenario(
        tmp_path,
        VEHICLE.format(id="p", depart="0", params=layout("2000,2500", "1,0", "2250,2500", "stop")),
        FLOW.format(
            id="f",
            attrs='begin="0" period="10" number="2"',
            params=layout("2500,3000", "0,-1", "2500,2700"),
        ),
        VEHICLE.format(id="b", depart="35", params=layout("2600,2200", "-1,0", "2300,2300")),
    )
    add = cfg.parent / "head-on.add.xml"  # f.1 enters once f.0 is 190 units away
    add.write_text(
        add.read_text().replace(
            "</vType>", '<param key="bridge.spawn_clearance" value="190"/></vType>'
        )
    )
    full, part = tmp_path / "full", tmp_path / "part"
    cmd = ["run", str(cfg)] if backend == "sumo" else ["kinematic", "--scenario", str(cfg)]
    assert main([*cmd, "--steps", "500", "--quiet", "--out", str(full)]) == 0
    assert main([*cmd, "--steps", "300", "--quiet", "--out", str(part)]) == 0
    again = ["run", str(cfg)] if backend == "sumo" else ["kinematic"]
    assert (
        main([*again, "--resume", str(part / "checkpoint-300.npz"), "--steps", "500", "--quiet"])
        == 0
    )
    a = pd.read_parquet(part / "trace.parquet")
    b = pd.read_parquet(full / "trace.parquet")
    p = b[b["id"] == "p"]
    assert p["step"].iloc[-1] < 299  # parked before the checkpoint
    assert first_rows(b).loc[["b", "f.1"], "step"].gt(300).all()  # entered after it
    if backend == "kinematic":
        pd.testing.assert_frame_equal(a, b, check_exact=True)
        return
    assert len(a) == len(b) and (a["id"].to_numpy() == b["id"].to_numpy()).all()
    cols = ["x", "y", "vx", "vy", "phi1", "phi2"]
    rel = np.abs(a[cols].to_numpy() - b[cols].to_numpy()) / np.maximum(
        np.abs(b[cols].to_numpy()), 1.0
    )
    assert rel.max() < 1e-9, rel.max()


@pytest.mark.parametrize("command", ["run", "kinematic"])
def test_a_learner_departing_at_the_last_step_is_not_counted_as_driving(tmp_path, command):
    """A learner admitted at the run's last step has driven no step: the summary said
    ``learners_at_end`` 2 against ``learners`` 1 (the plaza's flow, 300 steps: 33 of 32).
    The learners still driving at the end are those of the trace's last step."""
    cfg = scenario(
        tmp_path,
        VEHICLE.format(id="a", depart="0", params=layout("2000,2500", "1,0", "2250,2500")),
        VEHICLE.format(id="b", depart="5", params=layout("3000,2000", "0,1", "3000,2250")),
    )
    out = tmp_path / "o"
    args = [command, *(["--scenario"] if command == "kinematic" else []), str(cfg)]
    assert main([*args, "--steps", "50", "--quiet", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    trace = pd.read_parquet(out / "trace.parquet")
    last = trace[trace["step"] == trace["step"].max()]
    assert trace["id"].nunique() == s["learners"] == 1
    assert s["learners_at_end"] == last["id"].nunique() == 1
