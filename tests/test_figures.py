"""bridge.analysis.figures: every figure is written, non-empty, of the expected pixel size; the
loss figures' plotted data are read back from their axes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from bridge.analysis import encounters as E
from bridge.analysis import figures as F
from bridge.analysis import runs as A


@pytest.fixture(scope="module")
def states():
    """Two cars passing head-on (b on a's left) plus a third one far away."""
    t = np.arange(121.0)
    n = len(t)
    ra = np.stack((-600 + 10 * t, np.zeros(n)), 1)
    rb = np.stack((600 - 10 * t, np.full(n, 200.0)), 1)
    rc = np.stack((np.full(n, 3000.0), -2000 + 5 * t), 1)
    h = np.concatenate(
        (np.tile([1.0, 0.0], (n, 1)), np.tile([-1.0, 0.0], (n, 1)), np.tile([0.0, 1.0], (n, 1)))
    )
    speed = np.repeat([10.0, 10.0, 5.0], n)[:, None]
    dest = np.repeat([[2000.0, 0.0], [-2000.0, 200.0], [3000.0, 2000.0]], n, axis=0)
    return A.states_from_arrays(
        np.tile(t, 3),
        np.repeat(["a", "b", "c"], n),
        np.concatenate((ra, rb, rc)),
        h,
        speed * h,
        dest,
    )


@pytest.fixture
def drawn(monkeypatch):
    """The figures as drawn: each figure handed to ``save`` is kept open here."""
    figures = []
    save = F.save

    def keep(fig, path):
        figures.append(fig)
        fig.savefig(path, dpi=F.DPI)
        return Path(path)

    monkeypatch.setattr(F, "save", keep)
    yield figures
    monkeypatch.setattr(F, "save", save)
    for fig in figures:
        F.plt.close(fig)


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
    assert abs(A.decay_curve(h)[1] - 100.0) < 10.0


def test_loss_figure_plots_the_mean_loss_h_and_its_fit(tmp_path, drawn):
    t = np.arange(1500.0)
    h = 0.8 * np.exp(-t / 100.0) + 0.65  # H; the terms below are different curves
    terms = np.stack((h, h - 0.1, 0.05 + 0 * t, 0.05 + 0.01 * np.sin(t / 30.0)), 1)
    F.loss_figure(terms, tmp_path / "loss.png")
    (fig,) = drawn
    axes = fig.axes[:3]
    for ax in axes:  # every panel draws H(t) at its own steps
        x, y = ax.lines[0].get_xdata(), ax.lines[0].get_ydata()
        np.testing.assert_array_equal(y, h[x.astype(int)])
        np.testing.assert_array_equal(x, np.arange(x[0], x[-1] + 1))
    np.testing.assert_array_equal(axes[2].lines[0].get_ydata(), h)  # (c): the whole run
    assert axes[0].lines[0].get_xdata()[0] == 0  # (a) starts at the first step
    fit = axes[0].lines[1]  # the exponential fit of H: exact on an exact exponential
    np.testing.assert_allclose(
        fit.get_ydata(), 0.8 * np.exp(-fit.get_xdata() / 100.0) + 0.65, rtol=1e-6
    )
    assert "$\\tau$ = 100.0 steps" in fit.get_label()


def test_loss_band_figure_plots_the_mean_and_sd_over_seeds(tmp_path, drawn):
    t = np.arange(1200.0)
    a, b = 0.8 * np.exp(-t / 90.0) + 0.6, 0.8 * np.exp(-t / 110.0) + 0.62
    short = np.full(300, 0.7)  # a seed that diverged at step 300
    F.loss_band_figure({"paper": [a, b, short]}, tmp_path / "band.png")
    (fig,) = drawn
    whole = fig.axes[2]
    mean = np.concatenate(((a[:300] + b[:300] + 0.7) / 3, (a[300:] + b[300:]) / 2))
    three = np.stack((a[:300], b[:300], short))
    sd = np.concatenate((np.sqrt(((three - three.mean(0)) ** 2).mean(0)), np.abs(a - b)[300:] / 2))
    np.testing.assert_allclose(whole.lines[0].get_ydata(), mean, rtol=1e-14)
    band = whole.collections[0].get_paths()[0].vertices
    assert np.isclose(band[:, 1].max(), (mean + sd).max())
    assert np.isclose(band[:, 1].min(), (mean - sd).min())
    assert "3 seeds, 2 still running at the end" in whole.lines[0].get_label()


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
    sides = E.passing_sides(an.encounters)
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
    np.testing.assert_allclose(
        sorted(map(tuple, c)), sorted([(70, 130), (-70, 130), (-70, -130), (70, -130)]), atol=1e-12
    )
