"""Runs and FCD in pandas: readers, collision and encounter metrics, passing sides.

Readers turn every output of a run into plain DataFrames:

- :func:`read_fcd`: SUMO FCD as XML (also ``.xml.gz``; streamed), SUMO's tabular CSV (``;``), SUMO
  Parquet, or the standalone ``fcd.parquet`` -> columns ``time, id, type, x, y, angle,
  speed`` (SUMO's frame: front-bumper centre, navigational degrees; centres on request);
- :func:`read_run`: trace, FCD, summary and the full-resolution mean loss of a run folder.

Metrics work on a *states* table (:func:`states_from_trace`, :func:`states_from_fcd`):
one row per car per recorded frame with centre, unit heading, velocity, length, width.
Everything is vectorised per time step: the only Python loop is over frames (one k-d
tree query each); the rectangle test is :func:`bridge.metrics.rectangles_overlap`, the
same separating-axis test the run's loop counts with.

Passing side (the paper's emergent traffic rule, Fig. 1 b-c). For an encounter of cars A
and B, let û_A be A's direction of travel over the encounter (unit vector of its
displacement from the first to the last frame in reach; a car spinning on the spot in a
stall still has a front) and read, at the frame where B comes abreast of A (the sign of
û_A · (r_B − r_A) changes: B goes from ahead of A to behind it, or back),

    c_A = û_A × (r_B − r_A) = û_A,x (r_B − r_A)_y − û_A,y (r_B − r_A)_x,

the lateral offset of B in A's frame (positive: B on A's left). A that passes with B on
its right has kept (swerved) to the left: ``side_a = "left"`` (c_A < 0), the left-hand
traffic rule, the paper's "turns left in its own frame"; ``"right"`` (c_A > 0) is the
right-hand rule, B passing on A's left; |c_A| <= ``SIDE_TOLERANCE`` x distance is
``"none"``. If B never comes abreast inside the encounter, the side is read at closest
approach. Two cars of a head-on pair that both turn left both read "left": ``same_rule``.
The literal reading, with the instant heading ô_A at closest approach, is kept as
``side_a_closest``: it agrees for clean passes and can differ when two cars stall nose
to nose (closest approach before any lateral offset builds up) and then slide past.

Traffic rule (:func:`passes`, :func:`rule_test`): every pass within reach counts, not only
close ones; per car, the passes on its majority side against Binomial(n_i, 1/2) (a chi-square
across cars with its exact null distribution by simulation), the population's share of left
passes against 1/2 and its trend over time (Cochran–Armitage).
"""

from __future__ import annotations

import dataclasses
import json
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
from scipy.spatial import cKDTree

from bridge.config import ConfigError
from bridge.fcd import (  # noqa: F401  (re-exported: the readers lived here before)
    DEFAULT_LENGTH,
    DEFAULT_WIDTH,
    FCD_COLUMNS,
    TABULAR,
    XML_ATTRS,
    _find_fcd,
    _per_row,
    _summary_world,
    fcd_centres,
    fcd_lengths,
    read_fcd,
    read_summary,
    vtype_lengths,
)
from bridge.metrics import TAU_WINDOW, exponential, fit_tau, rectangles_overlap
from bridge.units import angle_to_heading

STATE_COLUMNS = ("time", "frame", "id", "x", "y", "hx", "hy", "vx", "vy", "length", "width")
SIDE_TOLERANCE = 1e-9
STEER_TOLERANCE = 5.0  # sideways move (model units) below which a car went straight


# -- readers ---------------------------------------------------------------------------


def read_trace(path) -> pd.DataFrame:
    """``trace.parquet`` of a run (one row per learning car per recorded step)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"no trace file {path}")
    try:
        return pd.read_parquet(path)
    except Exception as e:
        raise ConfigError(f"cannot read trace {path}: {type(e).__name__}: {e}") from None


@dataclass(frozen=True)
class Run:
    """One run folder, read.

    Attributes:
        path: the folder.
        summary: ``summary.json`` as a dict.
        trace: ``trace.parquet`` (model units, centres) or None.
        fcd: the FCD with centres (front-bumper -> centre by ``world.car_length``) or None.
        mean_loss: ``[T, 4]`` mean (H, phi0, phi1, phi2) at every step, from
            ``loss.parquet`` (full resolution even when the trace keeps every K-th step),
            else (a run written before that table) the last checkpoint's history, else
            averaged from the trace.
        loss_steps: ``[T]`` the steps of ``mean_loss``.
    """

    path: Path
    summary: dict
    trace: pd.DataFrame | None
    fcd: pd.DataFrame | None
    mean_loss: np.ndarray
    loss_steps: np.ndarray

    @property
    def car_length(self) -> float:
        return float(self.summary.get("config", {}).get("world", {}).get("car_length", 260.0))

    @property
    def car_width(self) -> float:
        return float(self.summary.get("config", {}).get("world", {}).get("car_width", 140.0))

    @property
    def eps(self) -> float:
        return float(self.summary.get("config", {}).get("model", {}).get("eps", 1.0))

    def states(self) -> pd.DataFrame:
        """The states table of the trace (else of the FCD)."""
        if self.trace is not None:
            return states_from_trace(self.trace, self.car_length, self.car_width, self.eps)
        if self.fcd is not None:
            return states_from_fcd(self.fcd, self.car_length, self.car_width)
        raise ConfigError(f"run {self.path} has neither trace nor FCD")


def last_checkpoint(directory: Path) -> Path | None:
    """The ``checkpoint-<step>.npz`` of the highest step, or None."""
    best, best_step = None, -1
    for p in directory.glob("checkpoint-*.npz"):
        try:
            step = int(p.stem.split("-", 1)[1])
        except ValueError:
            continue
        if step > best_step:
            best, best_step = p, step
    return best


def read_loss(path) -> tuple[np.ndarray, np.ndarray]:
    """``loss.parquet`` of a run: ``(mean loss [T, 4] (H, phi0, phi1, phi2), steps [T])``."""
    path = Path(path)
    try:
        t = pq.read_table(path, columns=["step", "H", "H0", "H1", "H2"])
    except Exception as e:
        raise ConfigError(f"cannot read loss table {path}: {type(e).__name__}: {e}") from None
    steps = t["step"].to_numpy()
    loss = np.column_stack([t[c].to_numpy() for c in ("H", "H0", "H1", "H2")])
    return loss.astype(np.float64).reshape(-1, 4), steps.astype(np.int64)


def checkpoint_mean_loss(path: Path) -> np.ndarray:
    """``[T, 4]`` mean loss per step up to a checkpoint's step.

    From the ``loss.parquet`` beside it (the rows before its step), else from the history
    a checkpoint written before that table holds.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            step = int(z["step"])
        metrics = meta["metrics"]
    except (OSError, ValueError, KeyError) as e:
        raise ConfigError(f"cannot read checkpoint {path}: {e}") from None
    if "mean_loss" in metrics:
        h = np.asarray(metrics["mean_loss"], dtype=np.float64)
        return h.reshape(-1, 4)
    table = path.parent / "loss.parquet"
    if not table.is_file():
        raise ConfigError(f"checkpoint {path} keeps no loss history and there is no {table}")
    loss, steps = read_loss(table)
    keep = steps < step
    if not np.array_equal(steps[keep], np.arange(step)):
        raise ConfigError(f"{table} does not hold every step before {step} of checkpoint {path}")
    return loss[keep]


def read_run(directory) -> Run:
    """A run folder (``bridge kinematic`` or ``bridge run``): trace, FCD, summary, loss.

    Raises:
        ConfigError: the folder or its summary is missing or unreadable.
    """
    d = Path(directory)
    if not d.is_dir():
        raise ConfigError(f"no run folder {d}")
    summary_path = d / "summary.json"
    if not summary_path.is_file():
        raise ConfigError(f"no summary.json in run folder {d}")
    summary = read_summary(summary_path)
    trace = read_trace(d / "trace.parquet") if (d / "trace.parquet").is_file() else None
    try:
        fcd_path = _find_fcd(d)
    except ConfigError:
        fcd_path = None
    fcd = read_fcd(fcd_path, lengths=fcd_lengths(summary)) if fcd_path is not None else None
    ckpt = last_checkpoint(d)
    if (d / "loss.parquet").is_file():
        loss, steps = read_loss(d / "loss.parquet")
    elif ckpt is not None:  # a run written before loss.parquet
        loss = checkpoint_mean_loss(ckpt)
        steps = np.arange(len(loss))
    elif trace is not None:
        g = trace.groupby("step")[["H", "H0", "H1", "H2"]].mean()
        loss, steps = g.to_numpy(), g.index.to_numpy()
    else:
        loss, steps = np.zeros((0, 4)), np.zeros(0, dtype=np.int64)
    return Run(d, summary, trace, fcd, loss, steps)


# -- states ----------------------------------------------------------------------------


def _frames(time: np.ndarray) -> np.ndarray:
    """Index of each row's frame (rank of its time among the recorded times)."""
    _, inverse = np.unique(time, return_inverse=True)
    return inverse.astype(np.int64)


def states_from_trace(
    trace: pd.DataFrame, length: float = DEFAULT_LENGTH, width: float = DEFAULT_WIDTH,
    eps: float = 1.0,
) -> pd.DataFrame:  # fmt: skip
    """The states table of a trace: ``time`` = step x eps, centres, headings, velocities.

    Returns:
        DataFrame with :data:`STATE_COLUMNS` (plus ``dest_x, dest_y``), sorted by time.
    """
    t = trace.sort_values("step", kind="stable")
    out = pd.DataFrame(
        {
            "time": t["step"].to_numpy(np.float64) * eps,
            "frame": _frames(t["step"].to_numpy()),
            "id": t["id"].astype(str).to_numpy(),
            "x": t["x"].to_numpy(), "y": t["y"].to_numpy(),
            "hx": t["hx"].to_numpy(), "hy": t["hy"].to_numpy(),
            "vx": t["vx"].to_numpy(), "vy": t["vy"].to_numpy(),
            "length": np.full(len(t), float(length)),
            "width": np.full(len(t), float(width)),
            "dest_x": t["dest_x"].to_numpy(), "dest_y": t["dest_y"].to_numpy(),
        }
    )  # fmt: skip
    return out


def states_from_fcd(fcd: pd.DataFrame, lengths=DEFAULT_LENGTH, widths=DEFAULT_WIDTH,
                    centres: bool = True) -> pd.DataFrame:  # fmt: skip
    """The states table of FCD: headings from the angle, velocity = speed x heading.

    Args:
        fcd: from :func:`read_fcd`.
        lengths, widths: numbers or mappings ``type -> value`` (FCD units).
        centres: whether ``fcd`` x, y are centres already (``read_fcd(..., lengths=...)``);
            if False they are converted from the front bumper here.
    """
    f = fcd.sort_values("time", kind="stable")
    if not centres:
        f = fcd_centres(f, lengths)
    h = angle_to_heading(f["angle"].to_numpy())
    speed = f["speed"].to_numpy(np.float64)
    return pd.DataFrame(
        {
            "time": f["time"].to_numpy(np.float64),
            "frame": _frames(f["time"].to_numpy()),
            "id": f["id"].astype(str).to_numpy(),
            "x": f["x"].to_numpy(np.float64), "y": f["y"].to_numpy(np.float64),
            "hx": h[:, 0], "hy": h[:, 1],
            "vx": speed * h[:, 0], "vy": speed * h[:, 1],
            "length": _per_row(f, lengths, "length"),
            "width": _per_row(f, widths, "width"),
        }
    )  # fmt: skip


def states_from_arrays(step, ids, r, heading, v, dest=None, length=DEFAULT_LENGTH,
                       width=DEFAULT_WIDTH) -> pd.DataFrame:  # fmt: skip
    """A states table from stacked arrays (hand-made configurations, tests, notebooks).

    Args:
        step: ``[m]`` time of each row; ids: ``[m]``; r, heading, v: ``[m, 2]``;
        dest: optional ``[m, 2]``; length, width: numbers or ``[m]``.
    """
    step, r, h, v = (np.asarray(a, dtype=np.float64) for a in (step, r, heading, v))
    d = {
        "time": step, "frame": _frames(step), "id": np.asarray(ids).astype(str),
        "x": r[:, 0], "y": r[:, 1], "hx": h[:, 0], "hy": h[:, 1], "vx": v[:, 0], "vy": v[:, 1],
        "length": np.broadcast_to(np.asarray(length, float), len(step)).copy(),
        "width": np.broadcast_to(np.asarray(width, float), len(step)).copy(),
    }  # fmt: skip
    if dest is not None:
        dest = np.asarray(dest, dtype=np.float64)
        d["dest_x"], d["dest_y"] = dest[:, 0], dest[:, 1]
    return pd.DataFrame(d).sort_values("time", kind="stable").reset_index(drop=True)


# -- pairs, collisions, encounters -----------------------------------------------------


def time_to_collision(p: np.ndarray, w: np.ndarray, distance) -> np.ndarray:
    """Constant-velocity time until two centres come within ``distance``.

    Args:
        p: ``[q, 2]`` r_B − r_A; w: ``[q, 2]`` v_B − v_A (per unit time).
        distance: collision distance of the centres, scalar or ``[q]``.

    Returns:
        ``[q]``: 0 where already within, inf where they never get that close.
    """
    a = (w * w).sum(1)
    bh = (p * w).sum(1)  # half of the linear coefficient
    c = (p * p).sum(1) - np.asarray(distance, float) ** 2
    disc = bh * bh - a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (-bh - np.sqrt(np.maximum(disc, 0.0))) / a
    t = np.where((disc >= 0) & (bh < 0) & (a > 0), t, np.inf)
    return np.where(c <= 0, 0.0, np.maximum(t, 0.0))


def pair_steps(states: pd.DataFrame, reach: float | None = None,
               collision_distance: float | None = None) -> pd.DataFrame:  # fmt: skip
    """Every pair of cars closer than ``reach`` at every frame, with geometry.

    The per-frame work is one k-d tree query (scipy's ``cKDTree.query_pairs``);
    everything after runs vectorised over all pair-steps at once, the rectangle test
    included (:func:`bridge.metrics.rectangles_overlap`).

    Args:
        states: a states table (:data:`STATE_COLUMNS`), sorted by time.
        reach: centre distance below which a pair is kept (default: 2 car lengths; never
            less than the largest two half-diagonals, so no overlap is missed).
        collision_distance: centre distance of the time-to-collision (default: the mean
            car width; two centres that close always mean overlapping rectangles).

    Returns:
        DataFrame ``frame, time, a, b, distance, cross_a, cross_b, along_a, along_b, ttc,
        overlap``; ids a < b (string order, as the run's collision counter keys its
        pairs); ``cross_a`` = ô_a × (r_b − r_a) (lateral offset of b in a's frame,
        positive: on a's left), ``along_a`` = ô_a · (r_b − r_a) (positive: b ahead of a),
        likewise ``cross_b``, ``along_b`` with a and b swapped; ``ax, ay, bx, by`` the
        two centres (model units); ``angle_a, angle_b`` the headings (radians, from +x).
    """
    length, width = states["length"].to_numpy(), states["width"].to_numpy()
    if reach is None:
        reach = 2.0 * float(length.max()) if len(length) else 0.0
    reach = max(float(reach), float(np.max(np.hypot(length, width))) if len(length) else 0.0)
    dc = float(width.mean()) if collision_distance is None and len(width) else collision_distance
    frame = states["frame"].to_numpy()
    r = states[["x", "y"]].to_numpy(np.float64)
    starts = np.searchsorted(frame, np.arange(frame.max() + 1 if len(frame) else 0))
    bounds = np.append(starts, len(frame))
    found = []
    for k in range(len(starts)):
        lo, hi = bounds[k], bounds[k + 1]
        if hi - lo < 2:
            continue
        pq = cKDTree(r[lo:hi]).query_pairs(reach, output_type="ndarray")
        if len(pq):
            found.append(pq + lo)
    rows = np.concatenate(found) if found else np.zeros((0, 2), dtype=np.int64)
    ids = states["id"].to_numpy().astype(str)
    swap = ids[rows[:, 0]] > ids[rows[:, 1]]
    rows[swap] = rows[swap][:, ::-1]
    i, j = rows[:, 0], rows[:, 1]
    h = states[["hx", "hy"]].to_numpy(np.float64)
    v = states[["vx", "vy"]].to_numpy(np.float64)
    d = r[j] - r[i]
    cross_a = h[i, 0] * d[:, 1] - h[i, 1] * d[:, 0]
    cross_b = -(h[j, 0] * d[:, 1] - h[j, 1] * d[:, 0])
    along_a = (h[i] * d).sum(1)
    along_b = -(h[j] * d).sum(1)
    overlap = rectangles_overlap(r[i], h[i], length[i], width[i], r[j], h[j], length[j], width[j])
    return pd.DataFrame(
        {
            "frame": frame[i],
            "time": states["time"].to_numpy()[i],
            "a": ids[i],
            "b": ids[j],
            "distance": np.hypot(d[:, 0], d[:, 1]),
            "cross_a": cross_a,
            "cross_b": cross_b,
            "along_a": along_a,
            "along_b": along_b,
            "ax": r[i, 0],
            "ay": r[i, 1],
            "bx": r[j, 0],
            "by": r[j, 1],
            "angle_a": np.arctan2(h[i, 1], h[i, 0]),
            "angle_b": np.arctan2(h[j, 1], h[j, 0]),
            "ttc": time_to_collision(d, v[j] - v[i], dc),
            "overlap": overlap,
        }
    ).sort_values(["a", "b", "frame"], kind="stable", ignore_index=True)


def _runs(ps: pd.DataFrame, max_gap: int = 1) -> np.ndarray:
    """Run number of each row of pair-steps sorted by (a, b, frame): a new run starts
    at a new pair or after a frame gap larger than ``max_gap``."""
    if len(ps) == 0:
        return np.zeros(0, dtype=np.int64)
    a, b, f = ps["a"].to_numpy(), ps["b"].to_numpy(), ps["frame"].to_numpy()
    new = np.ones(len(ps), dtype=bool)
    new[1:] = (a[1:] != a[:-1]) | (b[1:] != b[:-1]) | (f[1:] - f[:-1] > max_gap)
    return np.cumsum(new) - 1


def collisions(ps: pd.DataFrame) -> pd.DataFrame:
    """Collision events: runs of consecutive frames in which a pair overlaps.

    Matches :class:`bridge.metrics.CollisionCounter` on every-step data: an event is a
    pair that overlaps at a frame but did not at the frame before.

    Args:
        ps: from :func:`pair_steps`.

    Returns:
        DataFrame ``a, b, t_start, t_end, pair_steps, min_distance``, one row per event.
    """
    ov = ps[ps["overlap"]].reset_index(drop=True)
    run = _runs(ov)
    g = ov.groupby(run)
    return pd.DataFrame(
        {
            "a": g["a"].first(), "b": g["b"].first(),
            "t_start": g["time"].min(), "t_end": g["time"].max(),
            "pair_steps": g.size(), "min_distance": g["distance"].min(),
        }
    ).reset_index(drop=True)  # fmt: skip


def _side(cross: np.ndarray, distance: np.ndarray) -> np.ndarray:
    side = np.where(cross < 0, "left", "right").astype(object)
    side[np.abs(cross) <= SIDE_TOLERANCE * np.maximum(distance, 1.0)] = "none"
    return side


def encounters(ps: pd.DataFrame, first_frame: int | None = None,
               last_frame: int | None = None) -> pd.DataFrame:  # fmt: skip
    """Encounters: runs of consecutive frames in which a pair is within reach.

    Args:
        ps: from :func:`pair_steps`.
        first_frame, last_frame: the first and last frame of the data (to flag
            encounters cut off by the record; default: those of ``ps``).

    Returns:
        DataFrame, one row per encounter: ``a, b`` ids; ``t_start, t_end, t_closest``;
        ``min_distance`` (centre distance at closest approach); ``ttc_min`` (smallest
        constant-velocity time-to-collision from the start up to the closest approach);
        ``side_a, side_b`` (left / right / none: the side each car kept to when the
        other came abreast, else at closest approach; see the module docstring);
        ``side_a_closest, side_b_closest`` (the same read at closest approach only);
        ``abreast_a, abreast_b`` (the other car did come abreast); ``same_rule`` (both
        left or both right); ``swerve_a, swerve_b`` (how far each car moved sideways,
        across its heading at the start of the encounter, from that start to closest
        approach or first contact, whichever came first; positive: to its left; model
        units); ``steer_a, steer_b`` (``left`` / ``right`` / ``straight`` by the sign of
        the swerve, straight within ``STEER_TOLERANCE``: the way each car *tried* to avoid
        the other before touching it, the paper's "turns left / right in its own frame");
        ``same_steer``
        (both steered left or both right: Fig. 1 b; one left, one right: Fig. 1 c);
        ``overlap_steps`` (pair-steps with overlapping rectangles);
        ``complete`` (the pair came into reach and left it again inside the record:
        neither its first nor its last frame is the record's).
    """
    cols = ["a", "b", "t_start", "t_end", "t_closest", "min_distance", "ttc_min",
            "side_a", "side_b", "same_rule", "side_a_closest", "side_b_closest",
            "abreast_a", "abreast_b", "swerve_a", "swerve_b", "steer_a", "steer_b",
            "same_steer", "overlap_steps", "complete"]  # fmt: skip
    if len(ps) == 0:
        kinds = {"a": str, "b": str, "side_a": str, "side_b": str, "same_rule": bool,
                 "side_a_closest": str, "side_b_closest": str, "abreast_a": bool,
                 "abreast_b": bool, "steer_a": str, "steer_b": str, "same_steer": bool,
                 "overlap_steps": np.int64, "complete": bool}  # fmt: skip
        return pd.DataFrame({c: np.zeros(0, dtype=kinds.get(c, np.float64)) for c in cols})
    run = _runs(ps)
    work = ps.assign(run=run)
    g = work.groupby("run", sort=True)
    closest = g["distance"].idxmin().to_numpy()
    c = ps.loc[closest]
    # ttc over the approach: rows of the run at or before its closest frame
    upto = work["frame"].to_numpy() <= c["frame"].to_numpy()[run]
    ttc_min = work.loc[upto].groupby("run")["ttc"].min().reindex(g.size().index, fill_value=np.inf)
    near_a = _side(c["cross_a"].to_numpy(), c["distance"].to_numpy())
    near_b = _side(c["cross_b"].to_numpy(), c["distance"].to_numpy())
    # each car's direction of travel over the encounter: its own frame for the pass
    # (robust to a car spinning on the spot in a stall, unlike the instant heading)
    first_row, last_row = g.head(1).index.to_numpy(), g.tail(1).index.to_numpy()
    d = work[["bx", "by"]].to_numpy() - work[["ax", "ay"]].to_numpy()
    dist = work["distance"].to_numpy()
    sides = []
    for who, sign, fallback in (("a", 1.0, near_a), ("b", -1.0, near_b)):
        pos = work[[f"{who}x", f"{who}y"]].to_numpy()
        u = pos[last_row] - pos[first_row]
        u /= np.maximum(np.hypot(u[:, 0], u[:, 1]), 1e-300)[:, None]
        u = u[run]
        along = sign * (u * d).sum(1)
        cross = sign * (u[:, 0] * d[:, 1] - u[:, 1] * d[:, 0])
        sides.append(_abreast_side(along, cross, dist, run, fallback))
    (side_a, abreast_a), (side_b, abreast_b) = sides
    # how each car moved sideways while approaching: its displacement from the start of
    # the encounter to closest approach or first contact (whichever is first), across its
    # heading at the start (positive: to its left). Robust to a car that spins on the spot
    # (as cars do in an overlapping stall), unlike the net turn of its heading.
    frame = work["frame"].to_numpy()
    touch = np.full(len(closest), np.iinfo(np.int64).max)
    ov = work["overlap"].to_numpy()
    np.minimum.at(touch, run[ov], frame[ov])
    approach = frame <= np.minimum(c["frame"].to_numpy()[run], touch[run])
    end_row = np.array(first_row)
    rows = np.flatnonzero(approach)
    np.maximum.at(end_row, run[rows], rows)  # the last approach row of each run
    moves = []
    for who in ("a", "b"):
        pos = work[[f"{who}x", f"{who}y"]].to_numpy()
        ang = work[f"angle_{who}"].to_numpy()[first_row]
        dx, dy = (pos[end_row] - pos[first_row]).T
        moves.append(np.cos(ang) * dy - np.sin(ang) * dx)
    turn_a, turn_b = moves
    steer_a, steer_b = _steer(turn_a), _steer(turn_b)
    first = int(ps["frame"].min()) if first_frame is None else int(first_frame)
    last = int(ps["frame"].max()) if last_frame is None else int(last_frame)
    f0, f1 = g["frame"].min().to_numpy(), g["frame"].max().to_numpy()
    return pd.DataFrame(
        {
            "a": c["a"].to_numpy(),
            "b": c["b"].to_numpy(),
            "t_start": g["time"].min().to_numpy(),
            "t_end": g["time"].max().to_numpy(),
            "t_closest": c["time"].to_numpy(),
            "min_distance": c["distance"].to_numpy(),
            "ttc_min": ttc_min.to_numpy(),
            "side_a": side_a,
            "side_b": side_b,
            "same_rule": (side_a == side_b) & (side_a != "none"),
            "side_a_closest": near_a,
            "side_b_closest": near_b,
            "abreast_a": abreast_a,
            "abreast_b": abreast_b,
            "swerve_a": turn_a,
            "swerve_b": turn_b,
            "steer_a": steer_a,
            "steer_b": steer_b,
            "same_steer": (steer_a == steer_b) & (steer_a != "straight"),
            "overlap_steps": g["overlap"].sum().to_numpy().astype(np.int64),
            "complete": (f0 > first) & (f1 < last),
        }
    ).sort_values(["t_closest", "a", "b"], ignore_index=True)


def _steer(swerve: np.ndarray) -> np.ndarray:
    out = np.where(swerve > 0, "left", "right").astype(object)
    out[np.abs(swerve) <= STEER_TOLERANCE] = "straight"
    return out


def _abreast_side(along, cross, dist, run, fallback):
    """Side kept at the first frame the other car comes abreast (``along`` changes sign
    within the encounter; of the two frames straddling the change, the one nearer to
    abreast), else ``fallback``. Arrays per pair-step; returns ``(side [R], abreast [R])``."""
    ahead = along > 0
    flip = np.zeros(len(run), dtype=bool)
    flip[1:] = (run[1:] == run[:-1]) & (ahead[1:] != ahead[:-1])
    k = np.flatnonzero(flip)
    _, first = np.unique(run[k], return_index=True)
    k = k[first]
    pick = np.where(np.abs(along[k - 1]) < np.abs(along[k]), k - 1, k)
    side = np.array(fallback, dtype=object)
    side[run[pick]] = _side(cross[pick], dist[pick])
    abreast = np.zeros(len(fallback), dtype=bool)
    abreast[run[pick]] = True
    return side, abreast


def passing_sides(enc: pd.DataFrame) -> pd.DataFrame:
    """One row per car and encounter: ``time`` (closest approach), ``car``, ``other``,
    ``side`` (left / right / none), ``same_rule``, ``abreast`` (the other car came abreast
    of this one: the side was read at the pass, not at closest approach)."""
    a = pd.DataFrame({"time": enc["t_closest"], "car": enc["a"], "other": enc["b"],
                      "side": enc["side_a"], "same_rule": enc["same_rule"],
                      "abreast": enc["abreast_a"]})  # fmt: skip
    b = pd.DataFrame({"time": enc["t_closest"], "car": enc["b"], "other": enc["a"],
                      "side": enc["side_b"], "same_rule": enc["same_rule"],
                      "abreast": enc["abreast_b"]})  # fmt: skip
    return pd.concat([a, b], ignore_index=True).sort_values("time", kind="stable",
                                                            ignore_index=True)  # fmt: skip


def car_rules(enc: pd.DataFrame) -> pd.DataFrame:
    """Per car: passes kept left / right and its majority rule (``left``, ``right``, ``tie``)."""
    s = passing_sides(enc)
    counts = pd.crosstab(s["car"], s["side"]).reindex(columns=["left", "right"], fill_value=0)
    rule = np.where(counts["left"] > counts["right"], "left",
                    np.where(counts["right"] > counts["left"], "right", "tie"))  # fmt: skip
    return counts.assign(rule=rule)


# -- the traffic rule: statistics across cars and over time ----------------------------

RULE_SIMULATIONS = 10000  # draws of the Monte Carlo null distribution
RULE_SEED = 0  # its generator's seed: the p-value is a deterministic function of the table


def passes(enc: pd.DataFrame) -> pd.DataFrame:
    """The passes of a run: every car-side of a complete encounter within reach in which
    the other car came abreast, with a decided side.

    Not restricted to close encounters: a pair that passes 300 apart passes all the same.
    An encounter cut off by the record, a car the other never came abreast of (the side is
    then read at closest approach: a turn-away, not a pass) and a dead-centre side
    (``none``) are left out.

    Returns:
        :func:`passing_sides` rows (``time, car, other, side, same_rule, abreast``), side
        ``left`` or ``right``, sorted by time.
    """
    s = passing_sides(enc[enc["complete"].astype(bool)])
    keep = s["abreast"].astype(bool) & s["side"].isin(("left", "right"))
    return s[keep].reset_index(drop=True)


def majority_expectation(n) -> np.ndarray:
    """``E[max(K, n − K)]`` for ``K ~ Binomial(n, 1/2)``, per entry of ``n`` (``[c]``)."""
    from scipy.stats import binom

    n = np.atleast_1d(np.asarray(n, dtype=np.int64))
    out = np.zeros(len(n))
    for i, m in enumerate(n):
        k = np.arange(m + 1)
        out[i] = float((np.maximum(k, m - k) * binom.pmf(k, m, 0.5)).sum())
    return out


def cochran_armitage(left: np.ndarray, time: np.ndarray) -> tuple[float, float]:
    """Cochran–Armitage test for a linear trend of a share over time.

    ``z = Σ x_i (t_i − t̄) / sqrt(p̄ (1 − p̄) Σ (t_i − t̄)²)`` over passes ``i`` (x_i = 1
    for left), two-sided normal p-value. The score test of the slope of a logistic
    regression of the side on time.

    Args:
        left: ``[m]`` bool, the pass kept left; time: ``[m]`` its time.

    Returns:
        ``(z, p)``; NaNs when the share or the time does not vary.
    """
    from scipy.stats import norm

    x = np.asarray(left, dtype=np.float64)
    t = np.asarray(time, dtype=np.float64)
    if len(x) < 2:
        return math.nan, math.nan
    p, dt = x.mean(), t - t.mean()
    var = p * (1.0 - p) * float((dt * dt).sum())
    if var <= 0.0:
        return math.nan, math.nan
    z = float((x * dt).sum()) / math.sqrt(var)
    return z, float(2.0 * norm.sf(abs(z)))


@dataclass(frozen=True)
class RuleTest:
    """Does each car keep to one side, and does the population agree on one?

    Null hypothesis "no rule": every pass of every car is a fair coin, independently.
    Per car ``i``: ``n_i`` passes, ``k_i`` of them left. Across cars, the chosen test is
    the chi-square of the per-car counts against Binomial(n_i, 1/2),
    ``X² = Σ_i (2 k_i − n_i)² / n_i`` (each car's two-cell Pearson statistic, summed),
    with its exact null distribution by simulation (``p_sim``: RULE_SIMULATIONS draws of
    every k_i ~ Binomial(n_i, 1/2), ``(1 + #{X²_sim >= X²}) / (1 + draws)``) and the
    asymptotic chi-square p-value with one degree of freedom per car (``p_chi2``; poor for
    cars with few passes). A rule of each car's own (left- or right-handed) and a common
    rule both make X² large; ``p_population`` (exact two-sided binomial test of all left
    passes against 1/2) and the trend (Cochran–Armitage of left passes on time, positive
    z: more left later) tell a common rule, or a population converging on one.

    The two cars of one encounter, and the passes of one car, are not independent under
    the model (a head-on pair that goes straight reads the same side for both), so the
    p-values are those of the stated null, not of the dynamics.

    Attributes:
        passes: car-passes counted (see :func:`passes`); cars: cars with at least one.
        share_left: left passes / passes.
        majority_share: Σ_i max(k_i, n_i − k_i) / Σ_i n_i, the share of passes on each
            car's majority side; majority_expected: its expectation under the null.
        chi2, df, p_chi2, p_sim: the test across cars.
        p_population: binomial test of the total left count against 1/2.
        share_left_early, share_left_late: share of left passes in the first and the last
            third of the passes (by time).
        trend_z, trend_p: Cochran–Armitage trend of left passes over time.
    """

    passes: int
    cars: int
    share_left: float
    majority_share: float
    majority_expected: float
    chi2: float
    df: int
    p_chi2: float
    p_sim: float
    p_population: float
    share_left_early: float
    share_left_late: float
    trend_z: float
    trend_p: float

    def metrics(self) -> dict:
        """The fields as ``rule_*`` metrics (see :data:`METRIC_LABELS`)."""
        return {f"rule_{f.name}": getattr(self, f.name) for f in dataclasses.fields(self)}


def rule_test(table: pd.DataFrame, simulations: int = RULE_SIMULATIONS,
              seed: int = RULE_SEED) -> RuleTest:  # fmt: skip
    """:class:`RuleTest` of a passes table (:func:`passes`: ``time, car, side``)."""
    from scipy.stats import binomtest, chi2

    t = table.sort_values("time", kind="stable")
    left = (t["side"] == "left").to_numpy()
    m = len(t)
    counts = pd.crosstab(t["car"], t["side"]).reindex(columns=["left", "right"], fill_value=0)
    k = counts["left"].to_numpy(np.int64)
    n = k + counts["right"].to_numpy(np.int64)
    nan = math.nan
    if m == 0:
        return RuleTest(0, 0, nan, nan, nan, nan, 0, nan, nan, nan, nan, nan, nan, nan)
    x2 = float(((2 * k - n) ** 2 / n).sum())
    rng = np.random.default_rng(seed)
    hits, block = 0, max(1, 2**20 // len(n))  # draws per block: memory bounded for many cars
    for start in range(0, simulations, block):
        ks = rng.binomial(n, 0.5, size=(min(block, simulations - start), len(n)))
        sims = ((2 * ks - n) ** 2 / n).sum(1)
        # X² is a sum of rationals: compare with a tolerance, so a tie counts as >=
        hits += int((sims >= x2 * (1.0 - 1e-12) - 1e-12).sum())
    third = max(1, m // 3)
    z, p_trend = cochran_armitage(left, t["time"].to_numpy())
    return RuleTest(
        passes=m,
        cars=len(n),
        share_left=float(left.mean()),
        majority_share=float(np.maximum(k, n - k).sum() / n.sum()),
        majority_expected=float(majority_expectation(n).sum() / n.sum()),
        chi2=x2,
        df=len(n),
        p_chi2=float(chi2.sf(x2, len(n))),
        p_sim=(1 + hits) / (1 + simulations),
        p_population=float(binomtest(int(left.sum()), m, 0.5).pvalue),
        share_left_early=float(left[:third].mean()),
        share_left_late=float(left[-third:].mean()),
        trend_z=z,
        trend_p=p_trend,
    )


# -- arrivals and the loss -------------------------------------------------------------


def arrivals(trace: pd.DataFrame) -> pd.DataFrame:
    """Arrivals and trip times from a trace.

    With every step recorded the ``arrived`` flag is exact and the trip time is the
    run's (steps from the destination draw to the arriving move: the first trip of a
    car counts from its first step, the next ones from the step after the previous
    arrival). With a trace of every K-th step, arrivals are found where the destination
    changes between two recorded rows of a car, and trip times are known to K steps.

    Returns:
        DataFrame ``id, step, trip_time`` (``step``: the step whose move arrived).
    """
    t = trace.sort_values(["id", "step"], kind="stable")
    step, ids = t["step"].to_numpy(), t["id"].astype(str).to_numpy()
    steps = np.unique(step)
    contiguous = len(steps) < 2 or bool(np.all(np.diff(steps) == 1))
    same = np.zeros(len(t), dtype=bool)
    same[1:] = ids[1:] == ids[:-1]
    if contiguous:
        hit = t["arrived"].to_numpy(bool)
        at = step
    else:
        dx, dy = t["dest_x"].to_numpy(), t["dest_y"].to_numpy()
        changed = np.zeros(len(t), dtype=bool)
        changed[1:] = same[1:] & ((dx[1:] != dx[:-1]) | (dy[1:] != dy[:-1]))
        hit = np.zeros(len(t), dtype=bool)
        hit[:-1] = changed[1:]
        at = np.append(step[1:] - 1, 0)  # latest step the arriving move can have been
        hit |= t["arrived"].to_numpy(bool)
        at = np.where(t["arrived"].to_numpy(bool), step, at)
    first = pd.Series(step).groupby(ids).transform("min").to_numpy()
    a = pd.DataFrame({"id": ids[hit], "step": at[hit], "first": first[hit]})
    prev = a.groupby("id")["step"].shift(1)
    a["trip_time"] = np.where(prev.isna(), a["step"] + 1 - a["first"], a["step"] - prev)
    return a[["id", "step", "trip_time"]].astype({"trip_time": np.int64}).reset_index(drop=True)


def fit_decay(mean_loss: np.ndarray, window: int = TAU_WINDOW) -> tuple[float, float, float]:
    """``(A, tau, C)`` of H(t) = A exp(-t/tau) + C over the first ``window`` steps.

    The same fit as :func:`bridge.metrics.fit_tau` (same start values), keeping A and C
    for drawing; NaNs where the fit fails.
    """
    from scipy.optimize import OptimizeWarning, curve_fit

    y = np.asarray(mean_loss[:window], dtype=np.float64)
    tau = fit_tau(y, window)
    if not math.isfinite(tau):
        return math.nan, math.nan, math.nan
    t = np.arange(len(y), dtype=np.float64)
    c0 = float(np.mean(y[-max(1, len(y) // 10) :]))
    with warnings.catch_warnings():  # a flat series has no covariance; the fit stands
        warnings.simplefilter("ignore", OptimizeWarning)
        (a, tau, c), _ = curve_fit(exponential, t, y, p0=(y[0] - c0, 100.0, c0), maxfev=20000)
    return float(a), float(tau), float(c)


# -- one table of everything -----------------------------------------------------------


@dataclass(frozen=True)
class Analysis:
    """What :func:`analyse` found (all DataFrames; ``metrics`` a flat dict)."""

    states: pd.DataFrame
    pairs: pd.DataFrame
    collisions: pd.DataFrame
    encounters: pd.DataFrame
    arrivals: pd.DataFrame | None
    metrics: dict


def analyse(states: pd.DataFrame, trace: pd.DataFrame | None = None, reach=None,
            close: float | None = None) -> Analysis:  # fmt: skip
    """Collisions, encounters, passing sides (and arrivals from a trace) of one run.

    Args:
        states: a states table.
        trace: optional trace for arrivals and trip times.
        reach: see :func:`pair_steps`.
        close: encounters with a closest approach below this count for the passing-side
            shares (default: the car length: the pair really had to pass each other).

    Returns:
        :class:`Analysis`; ``metrics`` keys are documented in :data:`METRIC_LABELS`.
    """
    ps = pair_steps(states, reach)
    last = int(states["frame"].max()) if len(states) else 0
    enc = encounters(ps, 0, last)
    col = collisions(ps)
    car_steps = len(states)
    per_k = 1000.0 / car_steps if car_steps else math.nan
    if close is None:
        close = float(states["length"].max()) if len(states) else DEFAULT_LENGTH
    near = enc[(enc["min_distance"] < close) & enc["complete"]]
    sides = passing_sides(near)["side"]
    decided = sides[sides != "none"]
    m = {
        "frames": last + 1 if len(states) else 0,
        "cars": int(states["id"].nunique()),
        "car_frames": car_steps,
        "collision_events": len(col),
        "overlap_pair_steps": int(ps["overlap"].sum()),
        "collision_events_per_1000": len(col) * per_k,
        "overlap_pair_steps_per_1000": int(ps["overlap"].sum()) * per_k,
        "encounters": len(enc),
        "close_encounters": len(near),
        "min_centre_distance": float(enc["min_distance"].min()) if len(enc) else math.inf,
        "median_close_distance": float(near["min_distance"].median()) if len(near) else math.nan,
        "share_left": float((decided == "left").mean()) if len(decided) else math.nan,
        "share_same_rule": float(near["same_rule"].mean()) if len(near) else math.nan,
        **rule_test(passes(enc)).metrics(),
    }
    arr = None
    if trace is not None:
        arr = arrivals(trace)
        ids = trace["id"].nunique()
        m["arrivals"] = len(arr)
        m["share_arrived"] = arr["id"].nunique() / ids if ids else 0.0
        m["mean_trip_time"] = float(arr["trip_time"].mean()) if len(arr) else math.nan
    return Analysis(states, ps, col, enc, arr, m)


METRIC_LABELS = {
    "frames": ("frames analysed", "{:d}"),
    "cars": ("cars", "{:d}"),
    "car_frames": ("car-frames", "{:d}"),
    "tau": ("tau [steps] (fit of the first 1000 steps)", "{:.1f}"),
    "loss_plateau": ("mean loss, plateau (1000-end)", "{:.4f}"),
    "arrivals": ("arrivals", "{:d}"),
    "share_arrived": ("share arrived at least once", "{:.2f}"),
    "mean_trip_time": ("mean trip time [steps]", "{:.0f}"),
    "collision_events": ("collision events", "{:d}"),
    "collision_events_per_1000": ("collision events / 1000 car-frames", "{:.3f}"),
    "overlap_pair_steps": ("overlap pair-frames", "{:d}"),
    "overlap_pair_steps_per_1000": ("overlap pair-frames / 1000 car-frames", "{:.3f}"),
    "fcd_vehicles": ("vehicles in the FCD", "{:d}"),
    "fcd_persons": ("persons in the FCD", "{:d}"),
    "vehicle_vehicle_collision_events": ("collision events vehicle-vehicle", "{:d}"),
    "vehicle_person_collision_events": ("collision events vehicle-person", "{:d}"),
    "person_person_collision_events": ("collision events person-person", "{:d}"),
    "vehicle_collision_events": ("learner-SUMO vehicle collision events (run)", "{:d}"),
    "person_collision_events": ("learner-person collision events (run)", "{:d}"),
    "sensed_vehicles": ("SUMO vehicles sensed (run)", "{:d}"),
    "sensed_persons": ("persons sensed (run)", "{:d}"),
    "encounters": ("encounters (within 2 car lengths)", "{:d}"),
    "close_encounters": ("close encounters (closest < 1 car length)", "{:d}"),
    "min_centre_distance": ("min centre distance", "{:.1f}"),
    "median_close_distance": ("median closest distance, close encounters", "{:.1f}"),
    "share_left": ("share of passes keeping left", "{:.2f}"),
    "share_same_rule": ("share of close encounters, same rule", "{:.2f}"),
    "rule_passes": ("passes within reach (complete, abreast)", "{:d}"),
    "rule_cars": ("cars that passed", "{:d}"),
    "rule_share_left": ("share of passes keeping left (all passes)", "{:.3f}"),
    "rule_majority_share": ("share of passes on the car's majority side", "{:.3f}"),
    "rule_majority_expected": ("  expected with no rule (fair coin per pass)", "{:.3f}"),
    "rule_chi2": ("chi-square of per-car counts vs Binomial(n_i, 1/2)", "{:.1f}"),
    "rule_df": ("  degrees of freedom (cars)", "{:d}"),
    "rule_p_sim": ("  p, exact by simulation (10^4 draws)", "{:.4g}"),
    "rule_p_chi2": ("  p, asymptotic chi-square", "{:.4g}"),
    "rule_p_population": ("p, all left passes vs 1/2 (binomial)", "{:.4g}"),
    "rule_share_left_early": ("share left, first third of the passes", "{:.3f}"),
    "rule_share_left_late": ("share left, last third of the passes", "{:.3f}"),
    "rule_trend_z": ("trend of left passes over time, z (Cochran-Armitage)", "{:.2f}"),
    "rule_trend_p": ("  p, trend", "{:.4g}"),
}


def metrics_table(metrics: dict) -> str:
    """The metrics as an aligned two-column text table."""
    rows = []
    for key, (label, fmt) in METRIC_LABELS.items():
        if key not in metrics:
            continue
        v = metrics[key]
        try:
            text = "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else fmt.format(v)
        except (ValueError, TypeError):
            text = str(v)
        if key == "tau" and metrics.get("tau_fit", "ok") != "ok":
            text = metrics["tau_fit"]  # say why, rather than a number or n/a
        elif key == "tau" and metrics.get("tau_r2") is not None and text != "n/a":
            text += f" (R^2 {metrics['tau_r2']:.2f})"
        rows.append((label, text))
    width = max((len(k) for k, _ in rows), default=0)
    return "\n".join(f"  {k.ljust(width)}  {v}" for k, v in rows)


def circulation(states: pd.DataFrame, point, t0=None, t1=None) -> pd.DataFrame:
    """How each car went round ``point`` between ``t0`` and ``t1``.

    Returns:
        DataFrame indexed by id: ``swept`` (radians, counter-clockwise positive: the
        unwrapped change of the angle of r − point), ``closest`` (smallest distance to
        the point).
    """
    s = states
    if t0 is not None:
        s = s[s["time"] >= t0]
    if t1 is not None:
        s = s[s["time"] <= t1]
    s = s.sort_values(["id", "time"], kind="stable")
    d = s[["x", "y"]].to_numpy(np.float64) - np.asarray(point, dtype=np.float64)
    ang = np.arctan2(d[:, 1], d[:, 0])
    ids = s["id"].to_numpy()
    step = np.diff(ang, prepend=ang[:1])
    step = (step + np.pi) % (2 * np.pi) - np.pi  # unwrap per step
    step[np.r_[True, ids[1:] != ids[:-1]]] = 0.0
    out = pd.DataFrame({"id": ids, "swept": step, "closest": np.hypot(d[:, 0], d[:, 1])})
    return out.groupby("id").agg(swept=("swept", "sum"), closest=("closest", "min"))
