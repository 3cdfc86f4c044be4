"""The paper's figures from a run, as PNG (and a GIF animation), with matplotlib's Agg.

- :func:`loss_figure`: Fig. 2, the mean loss at three magnifications (a: the initial decay
  with the fitted exponential and tau; b: the first fluctuation cycles; c: the whole run);
  :func:`loss_band_figure`: the same averaged over seeds with a +-1 sd band.
- :func:`encounter_figure`: Fig. 1, trajectories of selected encounters with velocity
  arrows, the cars' rectangles at closest approach and the dashed line to the destination.
- :func:`sides_figure`: the passing sides over time (does one rule take over?).
- :func:`animate`: the run as a GIF (oriented car rectangles, destinations marked).

Lengths are model units (or metres for SUMO FCD) and times are steps (or seconds).
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402

from bridge.analysis.runs import decay_curve  # noqa: E402
from bridge.model.metrics import TAU_WINDOW, exponential  # noqa: E402

DPI = 100
COLOURS = plt.rcParams["axes.prop_cycle"].by_key()["color"]


def save(fig, path) -> Path:
    """Write ``fig`` to ``path`` (PNG, :data:`DPI`; folders made) and close it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def car_corners(centre: np.ndarray, heading: np.ndarray, length, width) -> np.ndarray:
    """Corners of oriented rectangles: ``[p, 4, 2]`` from centres and headings ``[p, 2]``."""
    h = np.asarray(heading, float)
    p = np.stack((-h[:, 1], h[:, 0]), 1)
    hl = 0.5 * np.asarray(length, float).reshape(-1, 1) * h
    hw = 0.5 * np.asarray(width, float).reshape(-1, 1) * p
    c = np.asarray(centre, float)
    return np.stack((c + hl + hw, c - hl + hw, c - hl - hw, c + hl - hw), 1)


# -- Fig. 2 ----------------------------------------------------------------------------


def _windows(n: int, tau: float) -> tuple[tuple[int, int], tuple[int, int]]:
    """Step ranges of panels a (the decay) and b (the first fluctuation cycles)."""
    t = tau if math.isfinite(tau) and 0 < tau < TAU_WINDOW else 100.0
    a_end = int(min(n, max(50, 6 * t)))
    b_start = min(int(5 * t), max(n - 2, 0))
    b_end = int(min(n, b_start + max(500, 15 * t)))
    return (0, a_end), (b_start, b_end)


def loss_figure(mean_loss: np.ndarray, path, title: str = "Mean loss", time_unit="steps"):
    """Fig. 2 of the paper from the mean loss of one run.

    Args:
        mean_loss: ``[T]`` H-bar per step, or ``[T, 4]`` (H, phi0, phi1, phi2).
        path: PNG to write.
    """
    h = np.asarray(mean_loss, dtype=np.float64)
    y = h[:, 0] if h.ndim == 2 else h
    t = np.arange(len(y))
    a, tau, c = decay_curve(y)
    (a0, a1), (b0, b1) = _windows(len(y), tau)
    fig = plt.figure(figsize=(11, 7.5), layout="constrained")
    grid = fig.add_gridspec(2, 2)
    axes = [fig.add_subplot(grid[0, 0]), fig.add_subplot(grid[0, 1]), fig.add_subplot(grid[1, :])]
    ax = axes[0]
    ax.plot(t[a0:a1], y[a0:a1], color=COLOURS[0], lw=1.2, label="mean loss $\\bar H$")
    if math.isfinite(tau):
        tt = np.linspace(a0, a1 - 1, 400)
        ax.plot(
            tt,
            exponential(tt, a, tau, c),
            "--",
            color=COLOURS[3],
            lw=1.5,
            label=f"fit $A e^{{-t/\\tau}} + C$, $\\tau$ = {tau:.1f} {time_unit}",
        )
        ax.text(
            0.97,
            0.55,
            f"$\\tau$ = {tau:.1f} {time_unit}",
            transform=ax.transAxes,
            ha="right",
            fontsize=13,
            color=COLOURS[3],
        )
    ax.set_title("(a) initial decay")
    axes[1].plot(t[b0:b1], y[b0:b1], color=COLOURS[0], lw=0.9, label="mean loss $\\bar H$")
    axes[1].set_title("(b) first fluctuation cycles")
    axes[2].plot(t, y, color=COLOURS[0], lw=0.6, label="mean loss $\\bar H$")
    axes[2].set_title("(c) the whole run")
    for ax in axes:
        ax.set_xlabel(f"time [{time_unit}]")
        ax.set_ylabel("mean loss $\\bar H$ (dimensionless)")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right")
    fig.suptitle(title)
    return save(fig, path)


def loss_band_figure(series: dict, path, title: str = "Mean loss over seeds"):
    """Fig. 2 averaged over seeds: mean +- 1 sd band per variant.

    Args:
        series: ``label -> list of [T_k]`` mean-loss series of the seeds; shorter ones
            (diverged runs) count where they exist.
        path: PNG to write.
    """
    fig = plt.figure(figsize=(11, 7.5), layout="constrained")
    grid = fig.add_gridspec(2, 2)
    axes = [fig.add_subplot(grid[0, 0]), fig.add_subplot(grid[0, 1]), fig.add_subplot(grid[1, :])]
    windows = None
    for k, (label, runs) in enumerate(series.items()):
        runs = [np.asarray(r, float) for r in runs if len(r)]
        if not runs:
            continue
        n = max(len(r) for r in runs)
        m = np.full((len(runs), n), np.nan)
        for i, r in enumerate(runs):
            m[i, : len(r)] = np.where(np.isfinite(r), r, np.nan)
        with warnings.catch_warnings():  # all-NaN columns after every seed diverged
            warnings.simplefilter("ignore", RuntimeWarning)
            mean, sd = np.nanmean(m, 0), np.nanstd(m, 0)
            count = np.sum(np.isfinite(m), 0)
        if windows is None:
            tau = decay_curve(mean)[1]
            windows = _windows(n, tau)
        t = np.arange(n)
        colour = COLOURS[k % len(COLOURS)]
        tau_text = ", ".join(f"{decay_curve(r)[1]:.0f}" for r in runs)
        for ax, (lo, hi) in zip(axes, (*windows, (0, n)), strict=True):
            ax.plot(
                t[lo:hi],
                mean[lo:hi],
                color=colour,
                lw=1.0,
                label=f"{label}: {len(runs)} seeds, {count[-1]} still running at the end"
                if ax is axes[2]
                else f"{label}: $\\tau$ per seed = {tau_text}",
            )
            ax.fill_between(
                t[lo:hi], (mean - sd)[lo:hi], (mean + sd)[lo:hi], color=colour, alpha=0.25, lw=0
            )
    for ax, name in zip(
        axes,
        ("(a) initial decay", "(b) first fluctuation cycles", "(c) the whole run"),
        strict=True,
    ):
        ax.set_title(f"{name}: mean over seeds, band = ±1 sd")
        ax.set_xlabel("time [steps]")
        ax.set_ylabel("mean loss $\\bar H$ (dimensionless)")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    fig.suptitle(title)
    return save(fig, path)


# -- Fig. 1 ----------------------------------------------------------------------------


def _draw_cars(ax, rows: pd.DataFrame, colours, alpha=0.35, edge=True) -> None:
    corners = car_corners(
        rows[["x", "y"]].to_numpy(),
        rows[["hx", "hy"]].to_numpy(),
        rows["length"].to_numpy(),
        rows["width"].to_numpy(),
    )
    ax.add_collection(
        PolyCollection(
            list(corners),
            facecolors=colours,
            alpha=alpha,
            edgecolors="k" if edge else "none",
            lw=0.6,
        )
    )


def draw_trajectories(
    ax,
    states: pd.DataFrame,
    ids,
    t0=None,
    t1=None,
    mark=None,
    arrows: int = 8,
    unit: str = "model units",
) -> None:
    """Trajectories of ``ids`` between ``t0`` and ``t1`` on ``ax`` (Fig. 1 style).

    Draws each path, a start dot, velocity arrows at ``arrows`` evenly spaced frames,
    the car rectangles at time ``mark`` (default: ``t1``), and a dashed line from the
    last position to the destination where the states carry ``dest_x, dest_y``.
    """
    s = states[states["id"].isin([str(i) for i in ids])]
    if t0 is not None:
        s = s[s["time"] >= t0]
    if t1 is not None:
        s = s[s["time"] <= t1]
    span = float(s["length"].max()) if len(s) else 1.0
    for k, i in enumerate(ids):
        c = s[s["id"] == str(i)]
        if c.empty:
            continue
        colour = COLOURS[k % len(COLOURS)]
        ax.plot(c["x"], c["y"], "-", color=colour, lw=1.5, label=f"car {i}")
        ax.plot(c["x"].iloc[0], c["y"].iloc[0], "o", color=colour, ms=5)
        pick = np.linspace(0, len(c) - 1, min(arrows, len(c))).astype(int)
        q = c.iloc[pick]
        ax.quiver(
            q["x"],
            q["y"],
            q["vx"],
            q["vy"],
            color=colour,
            angles="xy",
            scale_units="xy",
            scale=1.0 / (0.6 * span),
            width=0.004,
            zorder=3,
        )
        at = c.iloc[-1] if mark is None else c.iloc[int(np.argmin(np.abs(c["time"] - mark)))]
        _draw_cars(
            ax,
            at.to_frame().T.astype(
                {"x": float, "y": float, "hx": float, "hy": float, "length": float, "width": float}
            ),
            [colour],
        )
        if "dest_x" in c:
            last = c.iloc[-1]
            ax.plot(
                [last["x"], last["dest_x"]], [last["y"], last["dest_y"]], "--", color=colour, lw=1.0
            )
            ax.plot(last["dest_x"], last["dest_y"], "x", color=colour, ms=9, mew=2)
    if len(s):
        # frame the paths (destinations far away would shrink the cars to dots; their
        # dashed lines leave the frame towards them)
        cx, cy = s["x"].agg(["min", "max"]).to_numpy(), s["y"].agg(["min", "max"]).to_numpy()
        half = 0.5 * max(cx[1] - cx[0], cy[1] - cy[0]) + 1.5 * span
        mx, my = cx.mean(), cy.mean()
        ax.set_xlim(mx - half, mx + half)
        ax.set_ylim(my - half, my + half)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel(f"x [{unit}]")
    ax.set_ylabel(f"y [{unit}]")
    ax.grid(alpha=0.3)


def encounter_figure(
    states: pd.DataFrame,
    enc: pd.DataFrame,
    path,
    count: int = 4,
    pad: float = 150.0,
    unit: str = "model units",
    title: str = "Encounters (Fig. 1)",
) -> Path:
    """Trajectories of the first ``count`` encounters of ``enc`` (one panel each).

    Each panel spans [t_start − pad, t_end + pad]; rectangles at closest approach;
    velocity arrows (scaled: one car length per 0.6 speed units); dashed: to destination.
    """
    rows = enc.head(count)
    k = max(len(rows), 1)
    cols = min(k, 2)
    nrows = math.ceil(k / cols)
    fig, axes = plt.subplots(
        nrows, cols, figsize=(6.2 * cols, 5.6 * nrows), squeeze=False, layout="constrained"
    )
    for ax, (_, e) in zip(axes.flat, rows.iterrows(), strict=False):
        draw_trajectories(
            ax,
            states,
            [e["a"], e["b"]],
            e["t_start"] - pad,
            e["t_end"] + pad,
            mark=e["t_closest"],
            unit=unit,
        )
        ax.set_title(
            f"cars {e['a']} & {e['b']}, closest at t = {e['t_closest']:g}:\n"
            f"d = {e['min_distance']:.0f}, {e['a']} keeps {e['side_a']}, "
            f"{e['b']} keeps {e['side_b']}",
            fontsize=10,
        )
        ax.legend(loc="best", fontsize=8, title="dot: start; x: destination", title_fontsize=7)
    for ax in list(axes.flat)[len(rows) :]:
        ax.axis("off")
    if rows.empty:
        axes.flat[0].text(0.5, 0.5, "no encounter", ha="center", transform=axes.flat[0].transAxes)
    fig.suptitle(title)
    return save(fig, path)


def scenario_figure(
    states: pd.DataFrame, path, title: str, mark=None, unit: str = "model units", t1=None
) -> Path:
    """All cars of a small scenario (a preset) in one panel, Fig. 1 style."""
    ids = list(dict.fromkeys(states["id"]))
    fig, ax = plt.subplots(figsize=(7, 6.2), layout="constrained")
    draw_trajectories(ax, states, ids, t1=t1, mark=mark, arrows=10, unit=unit)
    ax.legend(
        loc="best", fontsize=8, title="dot: start; x: destination; box: car", title_fontsize=7
    )
    ax.set_title(title, fontsize=10)
    return save(fig, path)


# -- passing sides ---------------------------------------------------------------------


def sides_figure(
    sides: pd.DataFrame,
    path,
    bins: int = 20,
    time_unit: str = "steps",
    title: str = "Passing sides over time",
    t_range=None,
) -> Path:
    """Share of passes keeping left / right per time bin, and the encounter count.

    Args:
        sides: from :func:`bridge.analysis.encounters.passing_sides` (one row per car and
            encounter).
        t_range: ``(t0, t1)`` of the bins (default: the span of the encounters).
    """
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True, layout="constrained")
    s = sides[sides["side"] != "none"]
    if len(s):
        lo, hi = t_range if t_range is not None else (s["time"].min(), s["time"].max())
        lo, hi = float(lo), float(hi)
        edges = np.linspace(lo, hi if hi > lo else lo + 1.0, bins + 1)
        k = np.clip(np.digitize(s["time"], edges) - 1, 0, bins - 1)
        left = np.bincount(k[s["side"].to_numpy() == "left"], minlength=bins)
        right = np.bincount(k[s["side"].to_numpy() == "right"], minlength=bins)
        total = np.maximum(left + right, 1)
        mid, w = 0.5 * (edges[1:] + edges[:-1]), np.diff(edges)
        top.bar(mid, left / total, w, color=COLOURS[0], label="keeps left (left-hand rule)")
        top.bar(
            mid,
            right / total,
            w,
            bottom=left / total,
            color=COLOURS[1],
            label="keeps right (right-hand rule)",
        )
        same = np.bincount(k, weights=s["same_rule"].to_numpy(float), minlength=bins)
        bottom.bar(mid, left + right, w, color="0.7", label="passes (2 per encounter)")
        bottom.bar(mid, same, w, color=COLOURS[2], label="passes in same-rule encounters")
    else:
        top.text(0.5, 0.5, "no close encounter", ha="center", transform=top.transAxes)
    top.set_ylabel("share of passes")
    top.set_ylim(0, 1)
    top.set_title(title)
    bottom.set_ylabel("passes per bin")
    bottom.set_xlabel(f"time of closest approach [{time_unit}]")
    if len(s):
        top.legend(loc="upper right", fontsize=8)
        bottom.legend(loc="upper right", fontsize=8)
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
    return save(fig, path)


# -- animation -------------------------------------------------------------------------


def animate(
    states: pd.DataFrame,
    path,
    stride: int = 10,
    fps: int = 15,
    max_frames: int = 300,
    unit: str = "model units",
    dpi: int = 60,
    time_unit: str = "steps",
) -> Path:
    """The run as a GIF: oriented car rectangles, destinations marked (matplotlib's
    PillowWriter).

    Args:
        states: a states table (with ``dest_x, dest_y`` for the destinations).
        stride: keep every ``stride``-th recorded frame; raised so that at most
            ``max_frames`` frames are drawn.
    """
    from matplotlib.animation import FuncAnimation, PillowWriter

    frames = np.unique(states["frame"].to_numpy())
    stride = max(int(stride), math.ceil(len(frames) / max_frames), 1)
    frames = frames[::stride]
    by_frame = {f: g for f, g in states[states["frame"].isin(frames)].groupby("frame")}
    ids = sorted(states["id"].unique())
    colour_of = {i: COLOURS[k % len(COLOURS)] for k, i in enumerate(ids)}
    pad = float(states["length"].max())
    fig, ax = plt.subplots(figsize=(6.4, 6.4), layout="constrained")
    cx, cy = states["x"].agg(["min", "max"]).to_numpy(), states["y"].agg(["min", "max"]).to_numpy()
    half = 0.5 * max(cx[1] - cx[0], cy[1] - cy[0]) + pad
    ax.set_xlim(cx.mean() - half, cx.mean() + half)
    ax.set_ylim(cy.mean() - half, cy.mean() + half)
    ax.set_aspect("equal")
    ax.set_xlabel(f"x [{unit}]")
    ax.set_ylabel(f"y [{unit}]")
    ax.grid(alpha=0.3)
    cars = PolyCollection([], edgecolors="k", lw=0.4)
    ax.add_collection(cars)
    (dest,) = ax.plot([], [], "x", color="k", ms=5, label="destinations")
    ax.legend(loc="upper right", fontsize=8)
    title = ax.set_title("")

    def draw(f):
        g = by_frame[f]
        corners = car_corners(
            g[["x", "y"]].to_numpy(),
            g[["hx", "hy"]].to_numpy(),
            g["length"].to_numpy(),
            g["width"].to_numpy(),
        )
        cars.set_verts(list(corners))
        cars.set_facecolor([colour_of[i] for i in g["id"]])
        if "dest_x" in g:
            dest.set_data(g["dest_x"].to_numpy(), g["dest_y"].to_numpy())
        title.set_text(f"t = {g['time'].iloc[0]:g} {time_unit}")
        return cars, dest, title

    anim = FuncAnimation(fig, draw, frames=list(frames), blit=False)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    anim.save(path, writer=PillowWriter(fps=fps), dpi=dpi)
    plt.close(fig)
    return path


def metric_axis_figure(rows: pd.DataFrame, axis: str, metrics, path, title: str | None = None):
    """Each metric against one sweep axis: every completed trial (the seed spread, jittered
    on categorical axes) and the mean per axis value (over seeds and every other axis).

    Args:
        rows: the sweep's results (columns ``axis``, ``status`` and the metrics).
    """
    ok = rows[rows["status"] == "completed"]
    metrics = [m for m in metrics if m in ok.columns]
    cols = min(3, max(1, len(metrics)))
    nrows = -(-max(1, len(metrics)) // cols)
    fig, axs = plt.subplots(nrows, cols, figsize=(4.2 * cols, 3.2 * nrows), squeeze=False)
    values = list(dict.fromkeys(rows[axis].tolist()))
    numeric = all(
        isinstance(v, int | float | np.number) and not isinstance(v, bool) for v in values
    )
    if numeric:
        pos = {v: float(v) for v in values}
        positive = [v for v in values if float(v) > 0]
        log = len(positive) == len(values) and max(positive) / min(positive) >= 10
    else:
        pos = {v: float(i) for i, v in enumerate(values)}
        log = False
    rng = np.random.default_rng(0)
    for ax, m in zip(axs.ravel(), metrics, strict=False):
        x = ok[axis].map(pos).to_numpy(dtype=float)
        y = pd.to_numeric(ok[m], errors="coerce").to_numpy(dtype=float)
        if not numeric:
            x = x + rng.uniform(-0.12, 0.12, len(x))
        ax.scatter(x, y, s=14, alpha=0.5, color=COLOURS[0], label="trials")
        means = ok.assign(_y=y).groupby(axis, sort=False)["_y"].mean()
        mx = np.array([pos[v] for v in means.index])
        order = np.argsort(mx)
        ax.plot(mx[order], means.to_numpy()[order], "o-", color=COLOURS[1], label="mean")
        if log:
            ax.set_xscale("log")
        if not numeric:
            ax.set_xticks(list(pos.values()), [str(v) for v in values])
        ax.set_xlabel(axis)
        ax.set_ylabel(m)
    for ax in axs.ravel()[len(metrics) :]:
        ax.axis("off")
    axs.ravel()[0].legend(fontsize=8)
    fig.suptitle(title or f"metrics against {axis} (completed trials; mean over the rest)")
    fig.tight_layout()
    return save(fig, path)


def pareto_figure(points: pd.DataFrame, metrics, modes, path, title: str | None = None):
    """Two objectives of a search: every point, the infeasible ones hollow, the Pareto
    front (``points["best"]``) joined by a line."""
    a, b = metrics
    fig, ax = plt.subplots(figsize=(6, 4.5))
    feasible = points["feasible"].astype(bool)
    ax.scatter(
        points.loc[feasible, a], points.loc[feasible, b], color=COLOURS[0], label="feasible points"
    )
    if (~feasible).any():
        ax.scatter(
            points.loc[~feasible, a],
            points.loc[~feasible, b],
            facecolors="none",
            edgecolors=COLOURS[0],
            label="infeasible",
        )
    front = points[points["best"].astype(bool)].sort_values(a)
    ax.plot(front[a], front[b], "o-", color=COLOURS[3], label="Pareto front")
    ax.set_xlabel(f"{a} ({modes[0]})")
    ax.set_ylabel(f"{b} ({modes[1]})")
    ax.legend(fontsize=8)
    ax.set_title(title or "search points (means over each point's trials)")
    fig.tight_layout()
    return save(fig, path)


# -- walled worlds ---------------------------------------------------------------------


def walled_world_figure(panels: list[dict], path, title: str | None = None) -> Path:
    """One panel per walled world: the driving polygon and its obstacles (grey), each
    car's shortest route (grey, dashed), its start (dot) and destination (cross), and
    where runs drove (thin lines, one colour per run).

    Args:
        panels: each ``{"name", "polygon" [k, 2], "obstacles" [[k, 2], ...], "routes"
            [[p, 2], ...], "tracks": {label: DataFrame(id, step, x, y)}}``.
    """
    cols = len(panels)
    fig, axes = plt.subplots(1, cols, figsize=(5 * cols, 5), squeeze=False, layout="constrained")
    for ax, p in zip(axes.flat, panels, strict=True):
        ax.fill(*np.asarray(p["polygon"]).T, color="0.93", zorder=0)
        ax.plot(*np.vstack((p["polygon"], p["polygon"][:1])).T, color="0.3", lw=1.5)
        for ob in p["obstacles"]:
            ax.fill(*np.asarray(ob).T, color="0.45", zorder=2)
        for route in p["routes"]:
            ax.plot(*np.asarray(route).T, ls="--", lw=0.8, color="0.55")
            ax.plot(*route[0], "o", ms=3, color="0.2")
            ax.plot(*route[-1], "x", ms=5, color="0.2")
        for k, (label, rows) in enumerate(p.get("tracks", {}).items()):
            c = COLOURS[(3 * k) % len(COLOURS)]
            for _, car in rows.sort_values("step").groupby("id", sort=True):
                ax.plot(car["x"], car["y"], lw=0.7, color=c, alpha=0.8)
            ax.plot([], [], lw=0.7, color=c, label=label)
        ax.set_title(p["name"])
        ax.set_aspect("equal")
        if p.get("tracks"):
            ax.legend(fontsize=7, loc="upper right")
    if title:
        fig.suptitle(title)
    return save(fig, path)
