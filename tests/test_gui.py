"""``bridge run --gui``: the same loop through TraCI in sumo-gui, under Xvfb (skipped when
Xvfb is not installed), the destinations drawn, a screenshot read back pixel by pixel, and
the no-display error."""

import dataclasses
import os
import select
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from bridge.cli import main
from bridge.core.config import ModelConfig
from bridge.sim import presets as P
from bridge.sim.backend import KinematicBackend
from bridge.sim.coupling import Coupling
from bridge.sumo.backend import SumoBackend
from bridge.sumo.scenario import load_scenario, resolve
from bridge.sumo.view import DEST_SHAPE_PREFIX

ROOT = Path(__file__).resolve().parents[1]
THREE_WAY = ROOT / "scenarios" / "three-way.sumocfg"
STEPS_HOOK = 400


@pytest.fixture(scope="module")
def display():
    """An Xvfb server on a free display number (Xvfb picks it: -displayfd)."""
    if shutil.which("Xvfb") is None:
        pytest.skip("Xvfb is not installed (apt-get install xvfb)")
    r, w = os.pipe()
    proc = subprocess.Popen(
        ["Xvfb", "-displayfd", str(w), "-screen", "0", "1280x1024x24", "-nolisten", "tcp"],
        pass_fds=(w,),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    os.close(w)
    try:
        ready, _, _ = select.select([r], [], [], 20.0)
        number = os.read(r, 64).decode().strip() if ready else ""
        if not number:
            pytest.skip("Xvfb did not start")
        yield f":{number}"
    finally:
        os.close(r)
        proc.terminate()
        proc.wait(10)


def test_gui_needs_a_display(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    out = tmp_path / "out"
    assert main(["run", str(THREE_WAY), "--gui", "--steps", "3", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        "bridge run: error: --gui needs a display and $DISPLAY is not set "
        "(e.g. run under xvfb-run, or drop --gui)"
    ]
    assert not out.exists()


def test_gui_run_equals_the_libsumo_run(tmp_path, display, monkeypatch):
    """TraCI carries doubles: the sumo-gui run is the libsumo run."""
    monkeypatch.setenv("DISPLAY", display)
    gui, lib = tmp_path / "gui", tmp_path / "lib"
    args = ["run", str(THREE_WAY), "--steps", "40", "--quiet"]
    assert main(args + ["--gui", "--out", str(gui)]) == 0
    assert main(args + ["--out", str(lib)]) == 0
    a, b = pd.read_parquet(gui / "trace.parquet"), pd.read_parquet(lib / "trace.parquet")
    assert len(a) == len(b) == 40 * 3
    cols = ["x", "y", "vx", "vy", "dest_x", "dest_y"]
    assert np.abs(a[cols].to_numpy() - b[cols].to_numpy()).max() < 1e-9
    assert len(pd.read_parquet(gui / "fcd.parquet"))


def test_gui_shows_destinations_and_takes_a_screenshot(tmp_path, display, monkeypatch):
    monkeypatch.setenv("DISPLAY", display)
    run = resolve(load_scenario(THREE_WAY))
    backend = SumoBackend(run, gui=True)
    png = tmp_path / "gui.png"
    try:
        c = Coupling(
            backend, run.config, initial=run.initial, on_destinations=backend.show_destinations
        )
        for _ in range(20):
            c.step()
        poly = backend.api.polygon
        m = run.scale.metres
        for vid, dest in zip(("0", "1", "2"), run.initial.dest, strict=True):
            shape = np.array(poly.getShape(DEST_SHAPE_PREFIX + vid))
            assert np.allclose(shape.mean(0), dest * m, atol=1e-6)  # a disk round R
            assert poly.getType(DEST_SHAPE_PREFIX + vid) == "bridge.destination"
            assert poly.getColor(DEST_SHAPE_PREFIX + vid) == backend.api.vehicle.getColor(vid)
        # a redrawn destination moves its disk; a learner gone loses it
        moved = np.array([[1000.0, 1000.0], run.initial.dest[1]])
        backend.show_destinations(np.array(["0", "1"]), moved)
        assert np.allclose(np.array(poly.getShape(DEST_SHAPE_PREFIX + "0")).mean(0), 1000 * m)
        assert DEST_SHAPE_PREFIX + "2" not in poly.getIDList()
        colours = {vid: np.array(backend.api.vehicle.getColor(vid)[:3]) for vid in "012"}
        view = backend.api.gui.getIDList()[0]
        xmin, ymin, xmax, ymax = np.ravel(backend.api.gui.getBoundary(view))
        assert xmin < 0 < 100 < xmax and ymin < 0 < 100 < ymax  # the driving square in view
        backend.api.gui.screenshot(view, str(png))
        c.step()  # the screenshot is written at the next step
        c.close()
    finally:
        backend.close()
    assert png.exists() and png.stat().st_size > 1000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # what it shows: at each shown destination's place in the view (0's moved, 1's as
    # placed), a solid disk of that learner's colour and no other's; at 2's former
    # destination, nothing of its colour any more
    with Image.open(png) as im:
        pixels = np.asarray(im.convert("RGB")).astype(int)
    rows, cols = pixels.shape[:2]
    assert abs(cols / rows - (xmax - xmin) / (ymax - ymin)) < 0.01  # the whole view
    for vid, dest in zip(("0", "1", "2"), (*moved, run.initial.dest[2]), strict=True):
        x, y = dest * m
        px, py = (x - xmin) / (xmax - xmin) * cols, (ymax - y) / (ymax - ymin) * rows
        yy, xx = np.mgrid[:rows, :cols]
        near = np.hypot(xx - px, yy - py) < 6
        for other, colour in colours.items():
            hits = int((np.abs(pixels[near] - colour).sum(1) == 0).sum())
            if other == vid and vid != "2":
                assert hits >= 0.8 * near.sum(), (vid, hits, int(near.sum()))
            else:
                assert hits == 0, (vid, other, hits)


def test_the_destination_hook_follows_arrivals():
    """``Coupling(on_destinations=f)``: f(ids, dest) once at the spawn and after each
    arrival's redraw (no call on steps where nothing changed)."""
    p = P.get_preset("alone")
    config = p.config(ModelConfig(), steps=STEPS_HOOK)
    world = dataclasses.replace(config.world, arrival_radius=1400.0)  # arrive soon
    config = dataclasses.replace(config, world=world)
    init, _ = p.place(config.model, 0)
    calls = []

    def hook(ids, dest):
        calls.append((list(ids), dest.copy()))

    backend = KinematicBackend(["0"], world.car_length, world.car_width)
    c = Coupling(backend, config, initial=init, on_destinations=hook)
    assert len(calls) == 1 and calls[0][0] == ["0"]
    assert np.array_equal(calls[0][1], init.dest)
    arrivals = 0
    for _ in range(STEPS_HOOK):
        arrivals += int(c.step().arrived.sum())
        k = c.population.slots_of(["0"])
        assert np.array_equal(calls[-1][1], c.population.dest[k])
    c.close()
    assert arrivals >= 1 and len(calls) == 1 + arrivals
