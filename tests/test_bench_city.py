"""bench --city's generated city (bridge.experiments.bench_city): its geometry against the
net netgenerate writes, and one tiny pair of runs end to end.

The expectations come from the net file itself (lane shapes parsed here), not from the
grid arithmetic under test.
"""

import json
import re
import shutil
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from bridge.core.errors import ConfigError
from bridge.experiments import bench_city as bc


@pytest.fixture(scope="module")
def net(tmp_path_factory):
    folder = tmp_path_factory.mktemp("city")
    root = ET.parse(bc.grid_net(folder)).getroot()
    return {
        e.get("id"): np.array(
            [[float(v) for v in p.split(",")] for p in e.find("lane").get("shape").split()]
        )
        for e in root.iter("edge")
        if e.get("function") != "internal"
    }


def test_the_street_edges_are_the_nets_and_lie_where_the_grid_puts_them(net):
    ids, mid = bc.street_edges()
    assert len(ids) == len(set(ids)) == 2 * 2 * bc.GRID_JUNCTIONS * (bc.GRID_JUNCTIONS - 1)
    assert set(ids) <= set(net)
    for i, m in zip(ids, mid, strict=True):
        shape = net[i]
        centre = (shape.min(0) + shape.max(0)) / 2
        # a lane runs beside its edge's centre line: within a lane and a sidewalk of it
        assert np.hypot(*(centre - m)) < 8.0, (i, centre, m)


def test_the_learners_block_lies_far_from_every_lane(net):
    cx, cy = bc.BLOCK_CENTRE
    h = bc.BLOCK_SIDE_M / 2
    points = np.concatenate(list(net.values()))
    gap = np.hypot(
        np.maximum(0.0, np.abs(points[:, 0] - cx) - h),
        np.maximum(0.0, np.abs(points[:, 1] - cy) - h),
    )
    assert gap.min() > 70.0  # lanes' points (straight streets: their ends bound them)


def test_a_tiny_pair_runs_plain_sumo_and_the_bridge_on_the_same_city(tmp_path):
    files = bc.city(tmp_path / "c", 0.1, 40.0)
    row = bc.pair(files["plain"], files["bridge"], 30, 1, tmp_path)
    assert row["plain_running"] > 0 and row["ratio"] > 0.0 and row["rounds"] == 1
    assert row["bridge_sense_m"] == pytest.approx(82.6, abs=0.05)
    base = {"case": "city", "factor": 1.0, **row}
    half = {
        **base,
        "factor": 0.5,
        "between_ms_per_step": tuple(2 * v for v in row["between_ms_per_step"]),
    }
    table = bc.city_table([half, base])
    assert "the bridge's time between steps +100 %" in table


# A stand-in for the bench's child: its work grows with the steps it is given, the
# bridge's is 1.5x plain SUMO's per step and it has a set-up of its own (a run of steps 0
# is the imports alone), so the counts' arithmetic has a known answer.
FAKE_CHILD = """
import json, sys
kind, steps = sys.argv[1], int(sys.argv[3])
setup = 400_000 if kind == "bridge" and steps else 0
s = sum(range(setup + steps * (3000 if kind == "bridge" else 2000)))
print(json.dumps({"running": steps}))
"""


@pytest.mark.skipif(shutil.which("valgrind") is None, reason="needs valgrind")
def test_the_instruction_counts_give_the_bridge_s_overhead_per_step(monkeypatch):
    monkeypatch.setattr(bc, "CHILD", FAKE_CHILD)
    rows = bc.counted_rows(factors=(1.0, 2.0), steps=203)
    for row in rows:
        assert row["plain_running"] == 203
        assert row["plain_per_step"] > 1e4  # sum(range(2000)): thousands of bytecodes
        # (a step's 1000 more iterations: half of plain's per-step work)
        assert row["overhead_per_step"] / row["plain_per_step"] == pytest.approx(0.5, rel=0.02)
        assert row["loop_ratio"] == pytest.approx(1.5, rel=0.02)
        # set-up included: (400 000 + 203 * 3000) / (203 * 2000) iterations
        assert row["ratio"] == pytest.approx((4e5 + 203 * 3000) / (203 * 2000), rel=0.02)
    change = re.search(r"x2: the bridge's overhead per step ([-+][\d.]+) %", bc.counted_table(rows))
    assert abs(float(change.group(1))) < 1.0  # the same work per step at both factors


def test_bench_city_counts_instructions_or_times_cpu_as_asked(monkeypatch, capsys, tmp_path):
    import bridge.experiments.bench as bench
    from bridge.cli import main

    asked = []
    row = {"case": "c", "factor": 1.0, "plain_running": 1, "bridge_imports_instructions": 0}
    row.update(dict.fromkeys(("plain_instructions", "bridge_instructions"), 1e9))
    row.update(dict.fromkeys(("plain_setup_instructions", "bridge_setup_instructions"), 1e8))
    row.update(ratio=1.0, loop_ratio=1.0, plain_per_step=1e6, overhead_per_step=1e5)
    monkeypatch.setattr(bench, "counted_rows", lambda steps: asked.append(steps) or [row])
    monkeypatch.setattr(bench, "city_rows", lambda **kw: pytest.fail("timed, not counted"))
    out = tmp_path / "city.json"
    assert main(["bench", "--city", "instructions", "--quick", "--json", str(out)]) == 0
    assert asked == [300] and "| c | 1 | 1.00 (0.10) |" in capsys.readouterr().out
    assert json.loads(out.read_text()) == {"city": [row]}
    with pytest.raises(SystemExit) as e:  # one line, no traceback
        main(["bench", "--city", "watts"])
    assert e.value.code == 2
    assert "invalid choice: 'watts'" in capsys.readouterr().err


@pytest.mark.skipif(shutil.which("valgrind") is None, reason="needs valgrind")
def test_a_failed_counted_run_is_one_clear_error(monkeypatch, tmp_path):
    monkeypatch.setattr(bc, "CHILD", "import sys; sys.exit('no SUMO here')")
    jobs = [("plain", tmp_path / "a.sumocfg", 0, tmp_path), ("bridge", tmp_path / "b", 0, tmp_path)]
    with pytest.raises(ConfigError, match="a plain run failed: no SUMO here$"):
        bc.counted(jobs)


# A user's city in the stand-in: the bridge's overhead per step doubles after step 100 (its
# traffic grows), plain SUMO's work per step stays the same
GROWING_CHILD = """
import json, sys
kind, steps = sys.argv[1], int(sys.argv[3])
extra = 0 if kind == "plain" else 1000 * min(steps, 100) + 2000 * max(steps - 100, 0)
s = sum(range(steps * 2000 + extra))
print(json.dumps({"running": steps}))
"""


@pytest.mark.skipif(shutil.which("valgrind") is None, reason="needs valgrind")
def test_a_user_s_city_is_counted_in_two_halves(monkeypatch, tmp_path):
    monkeypatch.setattr(bc, "CHILD", GROWING_CHILD)
    cfgs = [tmp_path / "A.sumocfg", tmp_path / "plain.sumocfg"]
    for cfg in cfgs:
        cfg.write_text("<configuration/>")
    (row,) = bc.counted_files(*cfgs, steps=200)
    first, second = row["halves"]
    assert first / row["plain_per_step"] == pytest.approx(0.5, rel=0.03)
    assert second / first == pytest.approx(2.0, rel=0.03)
    # the whole run's: (100 * 1000 + 100 * 2000) / 200 more a step than plain's 2000
    assert row["ratio"] == pytest.approx((200 * 2000 + 3e5) / (200 * 2000), rel=0.02)
    table = bc.counted_table([row])
    said = rf"{re.escape(str(cfgs[0]))}: .* over the second \(\+(9\d|10\d)\.\d %\)"
    assert re.search(said, table)
    with pytest.raises(ConfigError, match="--city-steps must exceed 7"):
        bc.counted_files(*cfgs, steps=7)


def test_bench_city_files_run_the_user_s_pair(monkeypatch, capsys, tmp_path):
    import bridge.experiments.bench as bench
    from bridge.cli import main

    a, b = tmp_path / "A.sumocfg", tmp_path / "run.sumocfg"
    for cfg in (a, b):
        cfg.write_text("<configuration/>")
    asked = []
    row = {"case": str(a), "plain_running": 1, "bridge_imports_instructions": 0}
    row.update(dict.fromkeys(("plain_instructions", "bridge_instructions"), 1e9))
    row.update(dict.fromkeys(("plain_setup_instructions", "bridge_setup_instructions"), 1e8))
    row.update(ratio=1.0, loop_ratio=1.0, plain_per_step=1e6, overhead_per_step=1e5)
    row["halves"] = (1e5, 1.5e5)
    monkeypatch.setattr(bench, "counted_files", lambda *args: asked.append(args) or [row])
    monkeypatch.setattr(bench, "counted_rows", lambda **kw: pytest.fail("the generated city"))
    argv = ["bench", "--city", "instructions", "--city-files", f"{a},{b}", "--city-steps", "90"]
    assert main(argv) == 0
    assert asked == [(a, b, 90)]
    assert "over the second (+50.0 %)" in capsys.readouterr().out
    monkeypatch.setattr(bench, "file_rows", lambda *args: asked.append(args) or [])
    monkeypatch.setattr(bench, "city_table", lambda rows: "timed")
    assert main(["bench", "--city-files", f"{a},{b}", "--quick"]) == 0  # CPU seconds
    assert asked[-1] == (a, b, 300, 1)
    for bad, said in (
        (f"{a}", "--city-files takes two sumocfgs"),
        (f"{a},{tmp_path / 'none.sumocfg'}", "none.sumocfg is not a file"),
    ):
        assert main(["bench", "--city-files", bad]) == 2
        err = capsys.readouterr().err
        assert said in err and "Traceback" not in err


def test_a_failed_run_of_a_user_s_pair_is_one_line_that_says_which_file_goes_first(
    monkeypatch, tmp_path
):
    # (plain SUMO on the city with learners: libsumo refuses a learner without a route)
    monkeypatch.setattr(
        bc,
        "CHILD",
        "import sys\nsys.stderr.write('Traceback (most recent call last):\\n  File x\\n"
        "libsumo.TraCIException: Vehicle learner.0 has no route.\\n')\nsys.exit(1)",
    )
    cfgs = [tmp_path / "run.sumocfg", tmp_path / "A.sumocfg"]
    for cfg in cfgs:
        cfg.write_text("<configuration/>")
    with pytest.raises(ConfigError) as e:
        bc.file_rows(*cfgs, steps=10, rounds=1)
    said = str(e.value)
    assert "\n" not in said and "Traceback" not in said
    assert said.startswith("bench --city: a plain run failed: libsumo.TraCIException")
    assert said.endswith(
        "(--city-files takes the city with its learners first, then its files without them)"
    )
