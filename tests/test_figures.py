"""bridge.figures: every figure is written, non-empty, of the expected pixel size.

Their content is checked by looking at them (see the README figures)."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from bridge import analysis as A
from bridge import figures as F


@pytest.fixture(scope="module")
def states():
    """Two cars passing head-on (b on a's left) plus a third one far away."""
    t = np.arange(121.0)
    n = len(t)
    ra = np.stack((-600 + 10 * t, np.zeros(n)), 1)
    rb = np.stack((600 - 10 * t, np.full(n, 200.0)), 1)
    rc = np.stack((np.full(n, 3000.0), -2000 + 5 * t), 1)
    h = np.concatenate((np.tile([1.0, 0.0], (n, 1)), np.tile([-1.0, 0.0], (n, 1)),
                        np.tile([0.0, 1.0], (n, 1))))  # fmt: skip
    speed = np.repeat([10.0, 10.0, 5.0], n)[:, None]
    dest = np.repeat([[2000.0, 0.0], [-2000.0, 200.0], [3000.0, 2000.0]], n, axis=0)
    return A.states_from_arrays(np.tile(t, 3), np.repeat(["a", "b", "c"], n),
                                np.concatenate((ra, rb, rc)), h, speed * h, dest)  # fmt: skip


def _png(path, size):
    assert path.stat().st_size > 1000
    with Image.open(path) as im:
        assert im.format == "PNG"
        assert im.size == size


def test_loss_figure(tmp_path):
    t = np.arange(1500)
    rng = np.random.default_rng(0)
    h = 0.8 * np.exp(-t / 100.0) + 0.65 + 0.01 * np.sin(t / 30.0) + 0.002 * rng.normal(size=1500)
    p = F.loss_figure(np.stack((h, h, 0 * h, 0 * h), 1), tmp_path / "loss.png")
    _png(p, (1100, 750))
    assert abs(A.fit_decay(h)[1] - 100.0) < 10.0


def test_loss_band_figure_with_a_diverged_seed(tmp_path):
    t = np.arange(1200)
    runs = [0.8 * np.exp(-t / 90.0) + 0.6, 0.8 * np.exp(-t / 110.0) + 0.62, np.full(300, 0.7)]
    p = F.loss_band_figure({"paper": runs, "stabilised": runs[:2]}, tmp_path / "band.png")
    _png(p, (1100, 750))


def test_encounter_scenario_and_sides_figures(tmp_path, states):
    an = A.analyse(states)
    assert len(an.encounters) == 1
    _png(F.encounter_figure(states, an.encounters, tmp_path / "enc.png"), (620, 560))
    _png(F.encounter_figure(states, an.encounters.iloc[:0], tmp_path / "none.png"), (620, 560))
    _png(F.scenario_figure(states, tmp_path / "all.png", "three cars"), (700, 620))
    sides = A.passing_sides(an.encounters)
    _png(F.sides_figure(sides, tmp_path / "sides.png", t_range=(0, 120)), (900, 650))
    _png(F.sides_figure(sides.iloc[:0], tmp_path / "empty.png"), (900, 650))


def test_animation_gif(tmp_path, states):
    p = F.animate(states, tmp_path / "a.gif", stride=10, max_frames=300, dpi=50)
    with Image.open(p) as im:
        assert im.format == "GIF"
        assert im.n_frames == 13  # frames 0, 10, ..., 120
        assert im.size == (320, 320)
    # max_frames raises the stride
    p = F.animate(states, tmp_path / "b.gif", stride=1, max_frames=5, dpi=50)
    with Image.open(p) as im:
        assert im.n_frames <= 5


def test_car_corners():
    c = F.car_corners(np.array([[0.0, 0.0]]), np.array([[0.0, 1.0]]), 260.0, 140.0)[0]
    np.testing.assert_allclose(sorted(map(tuple, c)),
                               sorted([(70, 130), (-70, 130), (-70, -130), (70, -130)]),
                               atol=1e-12)  # fmt: skip
