"""bench --city's generated city (bridge.experiments.bench_city): its geometry against the
net netgenerate writes, and one tiny pair of runs end to end.

The expectations come from the net file itself (lane shapes parsed here), not from the
grid arithmetic under test.
"""

import xml.etree.ElementTree as ET

import numpy as np
import pytest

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
