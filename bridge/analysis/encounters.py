"""Encounters of pairs of cars, collisions and passing sides, from a states table.

A *states* table (:data:`bridge.analysis.runs.STATE_COLUMNS`) has one row per car per recorded
frame. :func:`pair_steps` finds every pair within reach at every frame (one k-d tree query
per frame, everything else vectorised; the rectangle test is
:func:`bridge.model.metrics.rectangles_overlap`, the same separating-axis test the run's loop
counts with); :func:`collisions` and :func:`encounters` are runs of its rows.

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

:func:`passes` keeps the car-sides that count for the traffic rule (its statistics:
:mod:`bridge.analysis.rules`).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from bridge.core import libm
from bridge.model.contacts import rectangles_overlap

SIDE_TOLERANCE = 1e-9
STEER_TOLERANCE = 5.0  # sideways move (model units) below which a car went straight
_ENCOUNTER_COLUMNS = {  # column -> dtype of an empty table, in the table's order
    "a": str,
    "b": str,
    "t_start": np.float64,
    "t_end": np.float64,
    "t_closest": np.float64,
    "min_distance": np.float64,
    "ttc_min": np.float64,
    "side_a": str,
    "side_b": str,
    "same_rule": bool,
    "side_a_closest": str,
    "side_b_closest": str,
    "abreast_a": bool,
    "abreast_b": bool,
    "swerve_a": np.float64,
    "swerve_b": np.float64,
    "steer_a": str,
    "steer_b": str,
    "same_steer": bool,
    "overlap_steps": np.int64,
    "complete": bool,
}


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


def frame_pairs(r: np.ndarray, reach: float, learner: np.ndarray | None = None) -> np.ndarray:
    """``[q, 2]`` row pairs ``i < j`` of one frame whose centres are at most ``reach`` apart.

    Args:
        r: ``[p, 2]`` the frame's centres.
        reach: the largest centre distance kept.
        learner: None (every pair) or ``[p]`` bool: only pairs with a learner in them,
            found by querying the learners against all bodies (a k-d tree each), so the
            work and memory grow with the learners' neighbours, not with all pairs.
    """
    from scipy.spatial import cKDTree  # (0.3 s to import: only when used)

    if learner is None:
        return cKDTree(r).query_pairs(reach, output_type="ndarray")
    mine = np.flatnonzero(learner)
    if len(mine) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    near = cKDTree(r[mine]).sparse_distance_matrix(cKDTree(r), reach, output_type="ndarray")
    i, j = mine[near["i"]], near["j"].astype(np.int64)
    # a learner with itself, and a learner pair found from both of its learners
    keep = (i != j) & ~(learner[j] & (j < i))
    return np.sort(np.column_stack((i[keep], j[keep])), axis=1)


def pair_steps(
    states: pd.DataFrame,
    reach: float | None = None,
    collision_distance: float | None = None,
    learner: np.ndarray | None = None,
) -> pd.DataFrame:
    """Every pair of cars within reach at every frame, with geometry.

    One k-d tree query per frame (:func:`frame_pairs`); the rest is vectorised over all
    pair-steps, the rectangle test (:func:`bridge.model.metrics.rectangles_overlap`) too.

    Args:
        states: a states table (:data:`bridge.analysis.runs.STATE_COLUMNS`), sorted by time.
        reach: centre distance up to which a pair is kept (default: 2 car lengths); a
            pair is also kept up to the sum of its two half-diagonals, so no overlap is
            missed (a per-pair bound: the same whichever other bodies a frame holds).
        collision_distance: centre distance of the time-to-collision (default: the mean
            car width; two centres that close always mean overlapping rectangles).
        learner: None (every pair) or ``[m]`` bool per row: only the pairs with at
            least one learner row in them.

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
    diag = np.hypot(length, width)
    widest = float(diag.max()) if len(diag) else 0.0
    dc = float(width.mean()) if collision_distance is None and len(width) else collision_distance
    frame = states["frame"].to_numpy()
    r = states[["x", "y"]].to_numpy(np.float64)
    found = []
    for lo, hi in frame_bounds(frame):
        if hi - lo >= 2:
            mask = None if learner is None else np.asarray(learner[lo:hi], dtype=bool)
            pq = frame_pairs(r[lo:hi], max(float(reach), widest), mask)
            if len(pq):
                found.append(pq + lo)
    rows = np.concatenate(found) if found else np.zeros((0, 2), dtype=np.int64)
    gap = np.hypot(*(r[rows[:, 1]] - r[rows[:, 0]]).T)
    rows = rows[gap <= np.maximum(float(reach), 0.5 * (diag[rows[:, 0]] + diag[rows[:, 1]]))]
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
            "angle_a": libm.atan2(h[i, 1], h[i, 0]),
            "angle_b": libm.atan2(h[j, 1], h[j, 0]),
            "ttc": time_to_collision(d, v[j] - v[i], dc),
            "overlap": overlap,
        }
    ).sort_values(["a", "b", "frame"], kind="stable", ignore_index=True)


def frame_bounds(frame: np.ndarray) -> list[tuple[int, int]]:
    """``(first, end)`` row ranges of each frame of a table sorted by ``frame``."""
    if len(frame) == 0:
        return []
    cut = np.flatnonzero(frame[1:] != frame[:-1]) + 1
    edges = np.concatenate(([0], cut, [len(frame)]))
    return list(zip(edges[:-1].tolist(), edges[1:].tolist(), strict=True))


def pair_runs(ps: pd.DataFrame, max_gap: int = 1) -> np.ndarray:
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

    Matches :class:`bridge.model.metrics.CollisionCounter` on every-step data: an event is a
    pair that overlaps at a frame but did not at the frame before.

    Args:
        ps: from :func:`pair_steps`.

    Returns:
        DataFrame ``a, b, t_start, t_end, pair_steps, min_distance``, one row per event.
    """
    ov = ps[ps["overlap"]].reset_index(drop=True)
    run = pair_runs(ov)
    g = ov.groupby(run)
    return pd.DataFrame(
        {
            "a": g["a"].first(),
            "b": g["b"].first(),
            "t_start": g["time"].min(),
            "t_end": g["time"].max(),
            "pair_steps": g.size(),
            "min_distance": g["distance"].min(),
        }
    ).reset_index(drop=True)


def _side(cross: np.ndarray, distance: np.ndarray) -> np.ndarray:
    side = np.where(cross < 0, "left", "right").astype(object)
    side[np.abs(cross) <= SIDE_TOLERANCE * np.maximum(distance, 1.0)] = "none"
    return side


def encounters(
    ps: pd.DataFrame, first_frame: int | None = None, last_frame: int | None = None
) -> pd.DataFrame:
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
    if len(ps) == 0:
        return pd.DataFrame({c: np.zeros(0, dtype=k) for c, k in _ENCOUNTER_COLUMNS.items()})
    run = pair_runs(ps)
    work = ps.assign(run=run)
    g = work.groupby("run", sort=True)
    c = ps.loc[g["distance"].idxmin().to_numpy()]  # each encounter's closest approach
    closest_frame = c["frame"].to_numpy()[run]  # per pair-step
    near_a = _side(c["cross_a"].to_numpy(), c["distance"].to_numpy())
    near_b = _side(c["cross_b"].to_numpy(), c["distance"].to_numpy())
    first_row, last_row = g.head(1).index.to_numpy(), g.tail(1).index.to_numpy()
    (side_a, abreast_a), (side_b, abreast_b) = _sides_when_abreast(
        work, run, first_row, last_row, near_a, near_b
    )
    swerve_a, swerve_b = _swerves(work, run, first_row, closest_frame)
    steer_a, steer_b = _steer(swerve_a), _steer(swerve_b)
    return pd.DataFrame(
        {
            "a": c["a"].to_numpy(),
            "b": c["b"].to_numpy(),
            "t_start": g["time"].min().to_numpy(),
            "t_end": g["time"].max().to_numpy(),
            "t_closest": c["time"].to_numpy(),
            "min_distance": c["distance"].to_numpy(),
            "ttc_min": _ttc_of_approach(work, g, closest_frame),
            "side_a": side_a,
            "side_b": side_b,
            "same_rule": (side_a == side_b) & (side_a != "none"),
            "side_a_closest": near_a,
            "side_b_closest": near_b,
            "abreast_a": abreast_a,
            "abreast_b": abreast_b,
            "swerve_a": swerve_a,
            "swerve_b": swerve_b,
            "steer_a": steer_a,
            "steer_b": steer_b,
            "same_steer": (steer_a == steer_b) & (steer_a != "straight"),
            "overlap_steps": g["overlap"].sum().to_numpy().astype(np.int64),
            "complete": _complete(ps, g, first_frame, last_frame),
        }
    ).sort_values(["t_closest", "a", "b"], ignore_index=True)


def _ttc_of_approach(work: pd.DataFrame, g, closest_frame: np.ndarray) -> np.ndarray:
    """Per encounter, the smallest time-to-collision over its rows at or before its
    closest approach (``closest_frame``: per pair-step)."""
    upto = work["frame"].to_numpy() <= closest_frame
    ttc = work.loc[upto].groupby("run")["ttc"].min()
    return ttc.reindex(g.size().index, fill_value=np.inf).to_numpy()


def _sides_when_abreast(work, run, first_row, last_row, near_a, near_b) -> list:
    """``[(side_a, abreast_a), (side_b, abreast_b)]``: the side each car kept to when the
    other came abreast (else ``near_*``, the side at closest approach), read in the car's
    direction of travel over the encounter, its own frame for the pass (robust to a car
    spinning on the spot in a stall, unlike the instant heading)."""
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
    return sides


def _swerves(work, run, first_row, closest_frame) -> list:
    """``[swerve_a, swerve_b]``: how each car moved sideways while approaching, its
    displacement from the start of the encounter to closest approach or first contact
    (whichever is first) across its heading at the start (positive: to its left). Robust
    to a car that spins on the spot (as cars do in an overlapping stall), unlike the net
    turn of its heading."""
    frame = work["frame"].to_numpy()
    touch = np.full(len(first_row), np.iinfo(np.int64).max)
    ov = work["overlap"].to_numpy()
    np.minimum.at(touch, run[ov], frame[ov])
    approach = frame <= np.minimum(closest_frame, touch[run])
    end_row = np.array(first_row)
    rows = np.flatnonzero(approach)
    np.maximum.at(end_row, run[rows], rows)  # the last approach row of each run
    moves = []
    for who in ("a", "b"):
        pos = work[[f"{who}x", f"{who}y"]].to_numpy()
        ang = work[f"angle_{who}"].to_numpy()[first_row]
        dx, dy = (pos[end_row] - pos[first_row]).T
        sin, cos = libm.sin_cos(ang)
        moves.append(cos * dy - sin * dx)
    return moves


def _complete(ps, g, first_frame, last_frame) -> np.ndarray:
    """Per encounter: neither its first nor its last frame is the record's."""
    first = int(ps["frame"].min()) if first_frame is None else int(first_frame)
    last = int(ps["frame"].max()) if last_frame is None else int(last_frame)
    return (g["frame"].min().to_numpy() > first) & (g["frame"].max().to_numpy() < last)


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
    a = pd.DataFrame(
        {
            "time": enc["t_closest"],
            "car": enc["a"],
            "other": enc["b"],
            "side": enc["side_a"],
            "same_rule": enc["same_rule"],
            "abreast": enc["abreast_a"],
        }
    )
    b = pd.DataFrame(
        {
            "time": enc["t_closest"],
            "car": enc["b"],
            "other": enc["a"],
            "side": enc["side_b"],
            "same_rule": enc["same_rule"],
            "abreast": enc["abreast_b"],
        }
    )
    return pd.concat([a, b], ignore_index=True).sort_values(
        "time", kind="stable", ignore_index=True
    )


def car_rules(enc: pd.DataFrame) -> pd.DataFrame:
    """Per car: passes kept left / right and its majority rule (``left``, ``right``, ``tie``)."""
    s = passing_sides(enc)
    counts = pd.crosstab(s["car"], s["side"]).reindex(columns=["left", "right"], fill_value=0)
    rule = np.where(
        counts["left"] > counts["right"],
        "left",
        np.where(counts["right"] > counts["left"], "right", "tie"),
    )
    return counts.assign(rule=rule)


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
