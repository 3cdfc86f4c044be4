"""Run analysis in pandas: a run folder, states tables, arrivals, the loss fit, one table.

- :func:`read_run`: trace, FCD, summary and the full-resolution mean loss of a run folder
  (the FCD readers: :mod:`bridge.analysis.fcd`);
- a *states* table (:func:`states_from_trace`, :func:`states_from_fcd`,
  :func:`states_from_arrays`): one row per car per recorded frame with centre, unit
  heading, velocity, length, width (:data:`STATE_COLUMNS`);
- :func:`arrivals` and trip times from a trace; :func:`saturated` learners (both network
  outputs at their limits: the car spins in place); :func:`decay_curve` of the mean loss;
- :func:`analyse`: collisions, encounters and passing sides (:mod:`bridge.analysis.encounters`), the
  traffic-rule statistics (:mod:`bridge.analysis.rules`) and arrivals of one run in one
  :class:`Analysis`; :func:`metrics_table` prints its metrics.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from bridge.analysis.encounters import (
    collisions,
    encounters,
    pair_steps,
    passes,
    passing_sides,
)
from bridge.analysis.fcd import (
    DEFAULT_LENGTH,
    DEFAULT_WIDTH,
    fcd_centres,
    fcd_lengths,
    find_fcd,
    per_row,
    read_fcd,
    read_summary,
)
from bridge.analysis.rules import rule_test
from bridge.core import libm
from bridge.core.errors import ConfigError
from bridge.core.units import angle_to_heading
from bridge.model import network
from bridge.model.metrics import TAU_WINDOW, fit_decay

STATE_COLUMNS = ("time", "frame", "id", "x", "y", "hx", "hy", "vx", "vy", "length", "width")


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
            else (a run folder without that table) the history its last checkpoint keeps,
            else averaged from the trace.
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
        world = self.summary.get("config", {}).get("world", {})
        return float(world.get("car_length", DEFAULT_LENGTH))

    @property
    def car_width(self) -> float:
        world = self.summary.get("config", {}).get("world", {})
        return float(world.get("car_width", DEFAULT_WIDTH))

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

    From the history the checkpoint keeps, if it keeps one, else from the rows before its
    step of the ``loss.parquet`` beside it.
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
        fcd_path = find_fcd(d)
    except ConfigError:
        fcd_path = None
    fcd = read_fcd(fcd_path, lengths=fcd_lengths(summary)) if fcd_path is not None else None
    ckpt = last_checkpoint(d)
    if (d / "loss.parquet").is_file():
        loss, steps = read_loss(d / "loss.parquet")
    elif ckpt is not None:  # no loss.parquet: the checkpoint's history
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
    trace: pd.DataFrame,
    length: float = DEFAULT_LENGTH,
    width: float = DEFAULT_WIDTH,
    eps: float = 1.0,
) -> pd.DataFrame:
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
            "x": t["x"].to_numpy(),
            "y": t["y"].to_numpy(),
            "hx": t["hx"].to_numpy(),
            "hy": t["hy"].to_numpy(),
            "vx": t["vx"].to_numpy(),
            "vy": t["vy"].to_numpy(),
            "length": np.full(len(t), float(length)),
            "width": np.full(len(t), float(width)),
            "dest_x": t["dest_x"].to_numpy(),
            "dest_y": t["dest_y"].to_numpy(),
        }
    )
    return out


def states_from_fcd(
    fcd: pd.DataFrame, lengths=DEFAULT_LENGTH, widths=DEFAULT_WIDTH, centres: bool = True
) -> pd.DataFrame:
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
            "x": f["x"].to_numpy(np.float64),
            "y": f["y"].to_numpy(np.float64),
            "hx": h[:, 0],
            "hy": h[:, 1],
            "vx": speed * h[:, 0],
            "vy": speed * h[:, 1],
            "length": per_row(f, lengths, "length"),
            "width": per_row(f, widths, "width"),
        }
    )


def states_from_arrays(
    step, ids, r, heading, v, dest=None, length=DEFAULT_LENGTH, width=DEFAULT_WIDTH
) -> pd.DataFrame:
    """A states table from stacked arrays (hand-made configurations, tests, notebooks).

    Args:
        step: ``[m]`` time of each row; ids: ``[m]``; r, heading, v: ``[m, 2]``;
        dest: optional ``[m, 2]``; length, width: numbers or ``[m]``.
    """
    step, r, h, v = (np.asarray(a, dtype=np.float64) for a in (step, r, heading, v))
    d = {
        "time": step,
        "frame": _frames(step),
        "id": np.asarray(ids).astype(str),
        "x": r[:, 0],
        "y": r[:, 1],
        "hx": h[:, 0],
        "hy": h[:, 1],
        "vx": v[:, 0],
        "vy": v[:, 1],
        "length": np.broadcast_to(np.asarray(length, float), len(step)).copy(),
        "width": np.broadcast_to(np.asarray(width, float), len(step)).copy(),
    }
    if dest is not None:
        dest = np.asarray(dest, dtype=np.float64)
        d["dest_x"], d["dest_y"] = dest[:, 0], dest[:, 1]
    return pd.DataFrame(d).sort_values("time", kind="stable").reset_index(drop=True)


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


def saturated(trace: pd.DataFrame, v_max: float = 1.0) -> pd.DataFrame:
    """Learners whose network outputs were saturated, from a trace (model units): rows
    whose velocity :func:`bridge.model.network.saturated` says so (the top speed, both
    outputs at +-1: the car turns 45 or 135 degrees every step, in place); rows without a
    loss (baselines) never count.

    Returns:
        DataFrame ``id, rows, first, last, at_end``: per learner with any such row, how
        many, the first and last such step, and whether its last row is one.
    """
    v = trace[["vx", "vy"]].to_numpy(np.float64)
    hit = network.saturated(v, v_max) & np.isfinite(trace["H"].to_numpy())
    ids = trace["id"].astype(str)
    last = trace["step"].groupby(ids).transform("max").to_numpy()
    t = pd.DataFrame({"id": ids.to_numpy()[hit], "step": trace["step"].to_numpy()[hit]})
    t["end"] = trace["step"].to_numpy()[hit] == last[hit]
    g = t.groupby("id", sort=True)
    out = pd.DataFrame(
        {
            "rows": g.size(),
            "first": g["step"].min(),
            "last": g["step"].max(),
            "at_end": g["end"].any(),
        }
    )
    return out.rename_axis("id").reset_index()


def decay_curve(mean_loss: np.ndarray, window: int = TAU_WINDOW) -> tuple[float, float, float]:
    """``(A, tau, C)`` of H(t) = A exp(-t/tau) + C over the first ``window`` steps, for
    drawing: :func:`bridge.model.metrics.fit_decay`'s fit; NaNs where it fails or is rejected
    (where :func:`bridge.model.metrics.fit_tau` is NaN).

    Args:
        mean_loss: ``[T]`` mean loss per step (steps 0, 1, ...).
    """
    f = fit_decay(mean_loss, window)
    return (f.a, f.tau, f.c) if f.ok else (math.nan, math.nan, math.nan)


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


def analyse(
    states: pd.DataFrame,
    trace: pd.DataFrame | None = None,
    reach=None,
    close: float | None = None,
    v_max: float = 1.0,
) -> Analysis:
    """Collisions, encounters, passing sides (and arrivals from a trace) of one run.

    Args:
        states: a states table.
        trace: optional trace for arrivals, trip times and :func:`saturated` learners.
        reach: see :func:`pair_steps`.
        close: encounters with a closest approach below this count for the passing-side
            shares (default: the car length: the pair really had to pass each other).
        v_max: the run's maximum speed (model units; its ``config.model.v_max``), for
            :func:`saturated`.

    Returns:
        :class:`Analysis`; ``metrics`` keys are documented in :data:`METRIC_LABELS`.
    """
    ps = pair_steps(states, reach)
    last = int(states["frame"].max()) if len(states) else 0
    enc = encounters(ps, 0, last)
    col = collisions(ps)
    if close is None:
        close = float(states["length"].max()) if len(states) else DEFAULT_LENGTH
    m = pair_metrics(
        enc,
        col,
        overlap_steps=int(ps["overlap"].sum()),
        car_frames=len(states),
        cars=int(states["id"].nunique()),
        frames=last + 1 if len(states) else 0,
        close=close,
    )
    arr = None
    if trace is not None:
        arr = arrivals(trace)
        ids = trace["id"].nunique()
        m["arrivals"] = len(arr)
        m["share_arrived"] = arr["id"].nunique() / ids if ids else 0.0
        m["mean_trip_time"] = float(arr["trip_time"].mean()) if len(arr) else math.nan
        sat = saturated(trace, v_max)
        m["saturated_cars"] = len(sat)
        m["saturated_rows"] = int(sat["rows"].sum())
        m["saturated_at_end"] = int(sat["at_end"].sum())
    return Analysis(states, ps, col, enc, arr, m)


def pair_metrics(
    enc: pd.DataFrame,
    col: pd.DataFrame,
    overlap_steps: int,
    car_frames: int,
    cars: int,
    frames: int,
    close: float,
    of=None,
) -> dict:
    """The metrics of a run's encounters and collisions (:data:`METRIC_LABELS`).

    Args:
        enc, col: from :func:`bridge.analysis.encounters.encounters` and ``collisions``.
        overlap_steps: pair-frames with overlapping rectangles.
        car_frames, cars, frames: rows, bodies and frames analysed.
        close: closest approach below which an encounter is close.
        of: None (every car's passes count) or the ids whose passes count (the sides
            and the traffic-rule test of the learners only, not of their partners).
    """
    per_k = 1000.0 / car_frames if car_frames else math.nan
    near = enc[(enc["min_distance"] < close) & enc["complete"]]
    sides = passing_sides(near)
    rule = passes(enc)
    if of is not None:
        sides, rule = sides[sides["car"].isin(of)], rule[rule["car"].isin(of)]
    decided = sides["side"][sides["side"] != "none"]
    return {
        "frames": frames,
        "cars": cars,
        "car_frames": car_frames,
        "collision_events": len(col),
        "overlap_pair_steps": overlap_steps,
        "collision_events_per_1000": len(col) * per_k,
        "overlap_pair_steps_per_1000": overlap_steps * per_k,
        "encounters": len(enc),
        "close_encounters": len(near),
        "min_centre_distance": float(enc["min_distance"].min()) if len(enc) else math.inf,
        "median_close_distance": float(near["min_distance"].median()) if len(near) else math.nan,
        "share_left": float((decided == "left").mean()) if len(decided) else math.nan,
        "share_same_rule": float(near["same_rule"].mean()) if len(near) else math.nan,
        **rule_test(rule).metrics(),
    }


METRIC_LABELS = {
    "frames": ("frames analysed", "{:d}"),
    "cars": ("cars", "{:d}"),
    "car_frames": ("car-frames", "{:d}"),
    "tau": ("tau [steps] (fit of the first 1000 steps)", "{:.1f}"),
    "loss_plateau": ("mean loss, plateau (1000-end)", "{:.4f}"),
    "arrivals": ("arrivals", "{:d}"),
    "share_arrived": ("share arrived at least once", "{:.2f}"),
    "mean_trip_time": ("mean trip time [steps]", "{:.0f}"),
    "saturated_cars": ("learners with saturated outputs (spinning in place)", "{:d}"),
    "saturated_rows": ("  their trace rows saturated", "{:d}"),
    "saturated_at_end": ("  saturated at their last row", "{:d}"),
    "collision_events": ("collision events", "{:d}"),
    "collision_events_per_1000": ("collision events / 1000 car-frames", "{:.3f}"),
    "overlap_pair_steps": ("overlap pair-frames", "{:d}"),
    "overlap_pair_steps_per_1000": ("overlap pair-frames / 1000 car-frames", "{:.3f}"),
    "pairs": ("pairs analysed (--pairs)", "{}"),
    "learners": ("learners in the FCD", "{:d}"),
    "fcd_vehicles": ("vehicles in the FCD", "{:d}"),
    "fcd_persons": ("persons in the FCD", "{:d}"),
    "fcd_passengers": ("persons seen riding a vehicle", "{:d}"),
    "fcd_passenger_rows": ("  their rows riding, left out", "{:d}"),
    "vehicle_vehicle_collision_events": ("collision events vehicle-vehicle", "{:d}"),
    "vehicle_person_collision_events": ("collision events vehicle-person", "{:d}"),
    "person_person_collision_events": ("collision events person-person", "{:d}"),
    "vehicle_collision_events": ("learner-SUMO vehicle collision events (run)", "{:d}"),
    "person_collision_events": ("learner-person collision events (run)", "{:d}"),
    "sensed_vehicles": ("SUMO vehicles sensed (run)", "{:d}"),
    "sensed_persons": ("persons sensed (run)", "{:d}"),
    "encounters": ("encounters (within 2 car lengths)", "{:d}"),
    "close_encounters": ("close encounters (completed, closest < 1 car length)", "{:d}"),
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
    ang = libm.atan2(d[:, 1], d[:, 0])
    ids = s["id"].to_numpy()
    step = np.diff(ang, prepend=ang[:1])
    step = (step + np.pi) % (2 * np.pi) - np.pi  # unwrap per step
    step[np.r_[True, ids[1:] != ids[:-1]]] = 0.0
    out = pd.DataFrame({"id": ids, "swept": step, "closest": np.hypot(d[:, 0], d[:, 1])})
    return out.groupby("id").agg(swept=("swept", "sum"), closest=("closest", "min"))
