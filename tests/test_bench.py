"""The benchmark runs every case and reports ratios (numbers are not asserted)."""

import json

import numpy as np
import pytest

import bridge.experiments.bench as bench
from bridge.cli import main
from bridge.experiments.bench import (
    PEAK_MEMORY,
    Case,
    bench_walls,
    cases_for,
    interleaved,
    run_bench,
)
from bridge.sim import coupling as coupling_module
from bridge.sim import lane


def test_interleaved_runs_the_cases_in_turns_of_one_untimed_call_and_a_burst():
    calls = []
    cases = [Case("a", lambda: calls.append("a")), Case("b", lambda: calls.append("b"), 2)]
    a, b = interleaved(cases, repeats=4, rounds=2, warmup=1)
    assert calls == ["a", "b"] + (["a"] * 3 + ["b"] * 2) * 2
    assert (a["repeats"], b["repeats"]) == (4, 2) and a["min"] <= a["median"] <= a["max"]


def test_bench_writes_every_case_and_ratio(tmp_path):
    out = tmp_path / "bench.json"
    text = run_bench([8], quick=True, out=out)
    got = json.loads(out.read_text())
    cases = {r["case"].split(" (")[0].split(":")[0] for r in got["rows"]}
    assert {
        "baseline",
        "fast exact",
        "cut-off 1000",
        "full loop step",
        bench.LOOP,
        "ORCA",
        "SUMO-coupled step",
        bench.SUMO_LOOP,
        "bare libsumo move-and-step loop",
        bench.DRIFT_STEP,
        bench.DRIFT_LOOP,
    } <= cases
    assert all(r["t"]["median"] > 0 for r in got["rows"] if "t" in r)
    assert "N=8: SUMO-coupled step - (bare libsumo + fast exact), us" in got["ratios"]
    assert f"N=8: {bench.SUMO_LOOP} - (bare libsumo + fast exact), us" in got["ratios"]
    assert f"N=8: the loop's cost = {bench.LOOP} / kernel (target <= 1.1)" in got["ratios"]
    assert "N=8: the portable target's cost = x86-64-v3 / this CPU's" in got["ratios"]
    assert "N=8: the walls' cost = 40 wall segments / fast exact" in got["ratios"]
    assert "N=8: the kinds path's cost = a person kind given / fast exact" in got["ratios"]
    assert f"N=8: the sub-step lane = {bench.DRIFT_STEP} / Coupling.run" in got["ratios"]
    assert bench_walls(1000.0).shape == (40, 4)
    assert got["meta"]["target"] == "x86-64-v3" and got["meta"]["cpu"]
    assert got["meta"]["omp_wait_policy"]  # the condition every case ran under
    (peak,) = [r for r in got["rows"] if r["case"] == PEAK_MEMORY]
    assert peak["n"] == 8 and peak["peak_mb"] > 50  # python + numpy + torch alone exceed it
    assert "| full loop step (exact, with metrics, no trace; a record a step) | 8 |" in text
    for name in (
        "straight",
        "orca",
        "social-force",
        "collision-free-speed",
        "anticipation-velocity",
    ):  # one row per baseline policy
        assert f"| full loop step, policy {name} | 8 |" in text


def test_the_drifting_world_takes_its_cars_through_the_lane(monkeypatch):
    """The sub-step case times the lane it names: bursts that carry the 20 cars (sensed
    by all, moving, never touched), K model steps per host step."""
    stops = []
    run = lane.run

    def spy(c, limit):
        got = run(c, limit)
        stops.append(None if got is None else (got[1], len(c.backend.read().sensed)))
        return got

    monkeypatch.setattr(coupling_module.lane, "run", spy)
    sim = bench.drifting_world(8)
    x0 = sim.backend.read().sensed.r[:, 0].copy()
    sim.run(3 * 78)
    assert sim.backend.inner.frame == 3 and sim.step_index == 3 * 78
    took = [s for s in stops if s is not None]
    assert len(took) > len(stops) / 2 and {s[1] for s in took} == {20}
    assert sim.metrics.collisions.sensed_pair_steps == 0
    assert np.allclose(sim.backend.read().sensed.r[:, 0] - x0, 3 * 78 * 0.8)


def test_beyond_the_exact_limit_only_the_cut_off_paths_run(monkeypatch):
    monkeypatch.setattr(bench, "EXACT_MAX_N", 4)
    monkeypatch.setattr(bench, "BASELINE_MAX_N", 4)
    monkeypatch.setattr(bench, "sumo_cases", lambda n, stack: [])
    rows = cases_for(8, repeats=2)
    timed = {r["case"].split(":")[0].split(" (")[0] for r in rows if "t" in r}
    assert "fast exact" not in timed and "baseline" not in timed
    assert {"cut-off 1000", "full loop step", bench.LOOP} <= timed
    assert f"| {PEAK_MEMORY} | 8 |" in bench.table(rows, [])


@pytest.mark.parametrize(
    "n, message",
    [
        ("50,x", "--n takes comma-separated integers, got '50,x'"),
        ("1", "--n needs particle counts >= 2, got '1'"),
        ("50,-3", "--n needs particle counts >= 2, got '50,-3'"),
        (",", "--n needs particle counts >= 2, got ','"),
    ],
)
def test_bench_n_is_validated_before_anything_runs(tmp_path, capsys, n, message):
    out = tmp_path / "bench.json"
    assert main(["bench", "--n", n, "--json", str(out)]) == 2
    captured = capsys.readouterr()
    assert captured.err.strip().splitlines() == [f"bridge bench: error: {message}"]
    assert captured.out == "" and not out.exists()


def test_the_first_run_rows_time_two_fresh_runs_and_their_difference():
    rows = bench.first_run_rows(steps=5)
    assert [r["case"] for r in rows] == [bench.FIRST_RUN, bench.SECOND_RUN]
    assert all(r["wall_s"] > 0.3 for r in rows)  # a python that imports bridge, SUMO
    diff, rate = [r for r in bench.ratios(rows) if r[0].startswith("main job")]
    assert diff[1] == rows[0]["wall_s"] - rows[1]["wall_s"]
    # the second run's own steps/s, as its summary.json has it: 5 steps, not the process
    assert rate[0].startswith("main job, second run: steps/s") and rate[1] == rate[2]
    assert rate[1] == rows[1]["steps_per_s"] and rate[1] > 5 / rows[1]["wall_s"]
    text = bench.table(rows, [])
    assert f"| {bench.FIRST_RUN} | 50 | {rows[0]['wall_s']:.2f} s wall |" in text
    assert f"| {rows[1]['steps_per_s']:.0f} |" in text


def test_the_city_fcd_row_analyses_a_file_of_the_asked_size(tmp_path):
    import pyarrow.parquet as pq

    path = tmp_path / "city.parquet"
    bench.city_fcd(path, 6000)
    t = pq.read_table(path)
    assert t.num_rows == 6000 and len(set(t.column("timestep_time").to_pylist())) == 3
    assert sum(i.startswith("l") for i in set(t.column("vehicle_id").to_pylist())) == 20
    (row,) = bench.fcd_rows([4000])
    assert row["n"] == 4000 and row["wall_s"] > 0 and row["peak_mb"] > 50
    assert "| 4000 rows |" in bench.table([row], [])
