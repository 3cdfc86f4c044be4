"""Placing learners (bridge.sumo.placement): moveToXY's matchThreshold is half the widest
lane plus half the widest learner plus the slack, and a learner is still captured onto a
lane it overlaps, off-road beyond it, exactly where it was put.

The expected threshold comes from the net file's lanes (SUMO's default width 3.2 m where
a lane gives none) and the scenario's vType, not from the function under test.
"""

import xml.etree.ElementTree as ET

import pytest
from test_sumo import libsumo, small_polygon

from bridge.sim.coupling import Coupling
from bridge.sumo.backend import SumoBackend
from bridge.sumo.scenario import load_scenario, resolve

LEARNER_WIDTH_M = 2.8  # scenarios/polygon.add.xml's autonomous vType


def test_learners_are_placed_with_the_threshold_of_the_widest_overlap(tmp_path, monkeypatch):
    cfg = small_polygon(tmp_path, n=2)
    lanes = ET.parse(tmp_path / "nets" / "polygon.net.xml").getroot().iter("lane")
    widest = max(float(lane.get("width", 3.2)) for lane in lanes)  # (the depot's: 3.2 m)
    expected = 0.5 * (widest + LEARNER_WIDTH_M) + 1.0
    run = resolve(load_scenario(cfg), steps=5)
    backend = SumoBackend(run)
    try:
        sent = []
        move = backend._move_to_xy
        monkeypatch.setattr(backend, "_move_to_xy", lambda *a: sent.append(a) or move(*a))
        c = Coupling(backend, run.config)
        for _ in range(2):
            c.step()
        assert len(sent) >= 4 and all(a[7] == pytest.approx(expected) for a in sent)
        a, b = backend.read().learners.ids
        # the net's frame lane runs north at x = 5001.6: one learner on its centre line,
        # one 3 m beyond the threshold from it (SUMO's default of 100 m would search it)
        x = (5001.6, 5001.6 + expected + 3.0)
        backend._send([a, b], x, (500.0, 500.0), (0.0, 0.0), (0.0, 0.0))
        backend.advance()
        assert libsumo.vehicle.getLaneID(a) == "frame_0"
        assert libsumo.vehicle.getLaneID(b) == ""
        assert libsumo.vehicle.getPosition(b) == (x[1], 500.0)
    finally:
        backend.close()
