"""What a preset run shows: its measured outcome, its figure, the README's figures and the
outcomes over seeds (the presets themselves: :mod:`bridge.sim.presets`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from bridge.analysis.encounters import encounters, pair_steps
from bridge.analysis.figures import draw_trajectories, plt
from bridge.analysis.runs import analyse, circulation, states_from_arrays
from bridge.core import libm
from bridge.core.config import ModelConfig, RunConfig, WorldConfig
from bridge.core.variants import get_variant
from bridge.sim.coupling import Coupling
from bridge.sim.layout import InitialPlacement
from bridge.sim.presets import CENTRE, PRESETS, get_preset, simulate_arrays


def simulate(
    config: RunConfig, initial: InitialPlacement, steps: int | None = None
) -> tuple[pd.DataFrame, Coupling]:
    """Run in memory: ``(states table with destinations, final coupling)``
    (:func:`bridge.sim.presets.simulate_arrays` as a states table)."""
    a, coupling = simulate_arrays(config, initial, steps)
    w = config.world
    states = states_from_arrays(
        a["step"], a["ids"], a["r"], a["heading"], a["v"], a["dest"], w.car_length, w.car_width
    )
    return states, coupling


def alignment(states: pd.DataFrame) -> pd.DataFrame:
    """Angle between each car's heading (the direction of its velocity whenever it moves)
    and the direction to its destination.

    Returns:
        DataFrame ``time, id, angle_deg, distance`` (degrees in [0, 180]).
    """
    to = states[["dest_x", "dest_y"]].to_numpy() - states[["x", "y"]].to_numpy()
    v = states[["hx", "hy"]].to_numpy()
    cos = (to * v).sum(1) / np.maximum(np.hypot(*to.T) * np.hypot(*v.T), 1e-300)
    return pd.DataFrame(
        {
            "time": states["time"],
            "id": states["id"],
            "angle_deg": np.degrees(libm.acos(np.clip(cos, -1.0, 1.0))),
            "distance": np.hypot(*to.T),
        }
    )


def outcome(name: str, states: pd.DataFrame) -> dict:
    """The measured outcome of a preset run (what the README reports).

    Keys: ``encounters`` (per pair: closest distance and time, sides, same rule,
    overlapping pair-steps), ``min_distance``, ``collision_events``,
    ``overlap_pair_steps``; ``alone``: the alignment angle at a few times and the first
    arrival; ``three-way``: the angle each car swept around the crossing point during
    the encounters and ``roundabout_like`` = every car went round the point in the same
    sense (all swept angles of one sign) without crossing it (closest > half a width).
    """
    an = analyse(states)
    enc = an.encounters
    out = {
        "preset": name,
        "min_distance": an.metrics["min_centre_distance"],
        "collision_events": an.metrics["collision_events"],
        "overlap_pair_steps": an.metrics["overlap_pair_steps"],
        "encounters": [
            {
                "pair": f"{e.a}-{e.b}",
                "t_closest": float(e.t_closest),
                "min_distance": round(float(e.min_distance), 1),
                "side_a": e.side_a,
                "side_b": e.side_b,
                "same_rule": bool(e.same_rule),
                "swerve_a": round(float(e.swerve_a), 1),
                "swerve_b": round(float(e.swerve_b), 1),
                "steer_a": e.steer_a,
                "steer_b": e.steer_b,
                "overlap_steps": int(e.overlap_steps),
            }
            for e in enc.itertuples()
        ],
    }
    if "dest_x" in states and name == "alone":
        al = alignment(states)
        for t in (0, 25, 50, 100, 500):
            row = al[al["time"] == t]
            if len(row):
                out[f"angle_deg_t{t}"] = round(float(row["angle_deg"].iloc[0]), 2)
        hit = al[al["distance"] <= WorldConfig().arrival_radius + 1.0]
        out["first_arrival_time"] = float(hit["time"].iloc[0]) if len(hit) else None
    if name == "three-way" and len(enc):
        c = circulation(states, CENTRE, enc["t_start"].min(), enc["t_end"].max())
        swept = c["swept"].to_numpy()
        out["swept_deg"] = {i: round(float(np.degrees(v)), 1) for i, v in c["swept"].items()}
        out["closest_to_crossing"] = {i: round(float(v), 1) for i, v in c["closest"].items()}
        out["roundabout_like"] = bool(
            (np.all(swept > 0) or np.all(swept < 0))
            and np.all(c["closest"] > 0.5 * WorldConfig().car_width)
        )
    return out


def preset_figure(name: str, states: pd.DataFrame, path, label: str = "") -> None:
    """The README figure of a preset run (Fig. 1 style), with its measured outcome.

    ``alone``: the first 300 steps (the turn towards the destination) and the angle
    between heading and destination direction over time; the others: every car from the
    start to 200 steps after the last encounter, rectangles at the closest approach.
    """
    out = outcome(name, states)
    ids = list(dict.fromkeys(states["id"]))
    if name == "alone":
        fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 5), layout="constrained")
        draw_trajectories(ax, states, ids, t1=300, arrows=12)
        ax.set_title("first 300 steps: the car turns from north to its destination (x)")
        ax.legend(
            loc="upper left",
            fontsize=8,
            title="arrows: velocity; dashed: to destination",
            title_fontsize=7,
        )
        al = alignment(states)
        al = al[al["time"] <= 300]
        bx.plot(al["time"], al["angle_deg"], color="C0", label="car 0")
        bx.set_xlabel("time [steps]")
        bx.set_ylabel("angle(heading, direction to destination) [degrees]")
        bx.set_title(f"alignment; first arrival at t = {out['first_arrival_time']:g}")
        bx.grid(alpha=0.3)
        bx.legend()
    else:
        enc = states_encounters(states)
        t1 = float(enc["t_end"].max()) + 200 if len(enc) else None
        fig, ax = plt.subplots(figsize=(7.5, 7), layout="constrained")
        mark = float(enc.loc[enc["min_distance"].idxmin(), "t_closest"]) if len(enc) else None
        draw_trajectories(ax, states, ids, t1=t1, mark=mark, arrows=10)
        lines = [
            f"{e['pair']}: d_min = {e['min_distance']:.0f}, steered {e['steer_a']} / "
            f"{e['steer_b']} before contact, passed keeping {e['side_a']} / "
            f"{e['side_b']}, overlap {e['overlap_steps']} steps"
            for e in out["encounters"]
        ]
        extra = ""
        if "roundabout_like" in out:
            swept = ", ".join(f"{v:.0f}°" for v in out["swept_deg"].values())
            extra = f"\nswept round the crossing point: {swept}; roundabout-like: " + (
                "yes" if out["roundabout_like"] else "no"
            )
        ax.set_title(
            f"{name}{label} (boxes at t = {mark:g})\n" + "\n".join(lines) + extra, fontsize=9
        )
        ax.legend(
            loc="upper left", fontsize=8, title="dot: start; x: destination", title_fontsize=7
        )
    fig.savefig(path, dpi=90)
    plt.close(fig)


def states_encounters(states: pd.DataFrame) -> pd.DataFrame:
    """Every encounter of a states table (:func:`bridge.analysis.encounters.encounters`)."""
    return encounters(pair_steps(states), 0, int(states["frame"].max()))


def readme_figures(directory, seed: int = 0) -> dict:
    """Run the four presets (their own lengths) with the paper's model and with the
    ``stabilised`` variant (:mod:`bridge.core.variants`), write ``preset-<name>.png`` and
    ``preset-<name>-stabilised.png`` into ``directory``; returns the outcomes."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    outcomes = {}
    stabilised = get_variant("stabilised").apply(ModelConfig())
    for tag, model in (("", ModelConfig()), ("-stabilised", stabilised)):
        for name, p in PRESETS.items():
            initial, _ = p.place(model, seed)
            states, _ = simulate(p.config(model, seed=seed), initial)
            label = ", stabilised" if tag else ", paper's model"
            preset_figure(name, states, d / f"preset-{name}{tag}.png", label=label)
            outcomes[name + tag] = outcome(name, states)
    return outcomes


def outcomes_over_seeds(
    name: str, seeds=range(5), model: ModelConfig | None = None, steps: int | None = None
) -> pd.DataFrame:
    """The preset over several seeds (fresh networks differ; the geometry does not):
    one row per seed and encounter (seed, pair, min_distance, sides, same_rule,
    overlap_steps, roundabout_like where defined)."""
    p, model = get_preset(name), model or ModelConfig()
    rows = []
    for seed in seeds:
        initial, _ = p.place(model, seed)
        states, _ = simulate(p.config(model, steps=steps, seed=seed), initial)
        out = outcome(name, states)
        for e in out["encounters"] or [{}]:
            rows.append(
                {
                    "seed": seed,
                    **e,
                    "roundabout_like": out.get("roundabout_like"),
                    "angle_deg_t100": out.get("angle_deg_t100"),
                    "first_arrival_time": out.get("first_arrival_time"),
                }
            )
    return pd.DataFrame(rows)


#: the table's presets (Fig. 1's) and models: (label, variant or None for the paper's)
TABLE_PRESETS = ("alone", "head-on", "head-on-opposite-rules", "three-way")
TABLE_MODELS = (("paper", None), ("stabilised", "stabilised"))


def _span(values, fmt: str = "{:.1f}") -> str:
    """``lo–hi`` of finite values (one value alone; none: n/a)."""
    v = [float(x) for x in values if x is not None and x == x]
    if not v:
        return "n/a"
    lo, hi = fmt.format(min(v)), fmt.format(max(v))
    return lo if lo == hi else f"{lo}–{hi}"


def _counts(pairs) -> str:
    """``a/b k×`` for each distinct pair of words, most frequent first."""
    tally = pd.Series([f"{a}/{b}" for a, b in pairs]).value_counts()
    return ", ".join(f"{k} {n}×" for k, n in tally.items())


def outcomes_table(outs=(), seeds=range(5)) -> str:
    """The Fig. 1 presets over ``seeds`` for the paper's model and the stabilised variant
    (:func:`outcomes_over_seeds`): one row each, the spans over seeds (the README's table,
    ``bridge reproduce --docs``; ``outs`` unused: nothing runs outside this process)."""
    head = (
        "| preset | model | closest | overlap steps | steer before closest | sides passed "
        "| roundabout-like | first arrival (alone) |"
    )
    lines = [head, "|---|---|---:|---:|---|---|---|---:|"]
    for name in TABLE_PRESETS:
        for label, variant in TABLE_MODELS:
            model = get_variant(variant).apply(ModelConfig()) if variant else ModelConfig()
            d = outcomes_over_seeds(name, seeds, model)
            enc = d.dropna(subset=["min_distance"]) if "min_distance" in d else d.iloc[:0]
            ring = d.groupby("seed")["roundabout_like"].first()
            cells = [
                _span(enc.get("min_distance", [])),
                _span(enc.get("overlap_steps", []), "{:.0f}"),
                _counts(zip(enc["steer_a"], enc["steer_b"], strict=True)) if len(enc) else "",
                _counts(zip(enc["side_a"], enc["side_b"], strict=True)) if len(enc) else "",
                f"{int(ring.sum())}/{len(ring)}" if ring.notna().all() else "",
                _span(d.get("first_arrival_time", []), "{:.0f}"),
            ]
            lines.append(f"| {name} | {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
