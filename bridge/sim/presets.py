"""The four encounter set-ups of the paper's Fig. 1 as deterministic kinematic presets.

``python -m bridge kinematic --preset NAME`` runs one of them; the model flags (lambda,
recurrence, ...) apply as usual. Positions, headings and destinations are fixed (see
each preset's description); fresh networks are drawn from the run's seed, except for
``head-on-opposite-rules`` whose networks are pre-trained (see
:func:`opposite_rule_networks`). Later destinations (after an arrival) are drawn from the
seeded world stream as in any run. The world is the paper's: a square of side 5000,
cars 260 x 140, model units throughout.

- ``alone``: one car, heading north, its destination 1500 to the east: it turns and
  aligns its velocity with the direction to the destination (Fig. 1 a).
- ``head-on``: two cars 1200 apart on one line, facing each other, each heading for a
  point 900 behind the other (Fig. 1 b).
- ``head-on-opposite-rules``: the same geometry, the networks pre-trained to pass on
  opposite sides (Fig. 1 c).
- ``three-way``: three cars 700 from a common point at 120 degrees, each heading through
  it to a destination 700 beyond (Fig. 1 d).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from bridge.core.config import ModelConfig, OutputConfig, RunConfig, WorldConfig
from bridge.core.errors import ConfigError
from bridge.model.network import N_HIDDEN
from bridge.sim.coupling import kinematic_world
from bridge.sim.layout import InitialPlacement

if TYPE_CHECKING:  # the analysis (pandas, 0.3 s) is imported where used: the CLI imports
    import pandas as pd  # the presets for their names, a run never needs it

SIZE = 5000.0
CENTRE = np.array([2500.0, 2500.0])
HALF_GAP = 600.0  # head-on: each car starts this far from the meeting point
BEYOND = 1500.0  # head-on: destinations this far past the meeting point
PRETRAIN_OFFSET = (80.0, 120.0, 160.0, 200.0)  # lateral offsets tried when pre-training
PRETRAIN_STEPS = 1400
OUTPUT_ROW = N_HIDDEN + 1  # receiver of w2, the lateral output in the car's frame


@dataclass(frozen=True)
class Preset:
    """One encounter set-up.

    Attributes:
        name: the ``--preset`` name.
        description: one line.
        n: number of cars.
        steps: a run length that shows the whole encounter.
        place: ``(model, seed) -> (InitialPlacement, info)``; info goes to the summary.
    """

    name: str
    description: str
    n: int
    steps: int
    place: Callable[[ModelConfig, int], tuple[InitialPlacement, dict]]

    def world(self) -> WorldConfig:
        return WorldConfig(n=self.n, size=SIZE)

    def config(
        self,
        model: ModelConfig | None = None,
        steps: int | None = None,
        seed: int = 0,
        output: OutputConfig | None = None,
    ) -> RunConfig:
        return RunConfig(
            model or ModelConfig(),
            self.world(),
            output or OutputConfig(),
            steps=self.steps if steps is None else steps,
            seed=seed,
        )


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _head_on(offset: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Car 0 from the west heading east, car 1 from the east heading west, car 1
    shifted by ``offset`` along +y (so ``offset < 0`` puts it on car 0's right)."""
    r = np.array([CENTRE + (-HALF_GAP, 0.0), CENTRE + (HALF_GAP, offset)])
    heading = np.array([[1.0, 0.0], [-1.0, 0.0]])
    dest = np.array([CENTRE + (BEYOND, 0.0), CENTRE + (-BEYOND, offset)])
    return r, heading, dest


def place_alone(model: ModelConfig, seed: int) -> tuple[InitialPlacement, dict]:
    r = np.array([CENTRE + (-750.0, 0.0)])
    dest = np.array([CENTRE + (750.0, 0.0)])
    return InitialPlacement(r, np.array([[0.0, 1.0]]), dest), {}


def place_head_on(model: ModelConfig, seed: int) -> tuple[InitialPlacement, dict]:
    return InitialPlacement(*_head_on()), {}


def place_three_way(model: ModelConfig, seed: int) -> tuple[InitialPlacement, dict]:
    angles = np.radians([90.0, 210.0, 330.0])
    out = np.stack((np.cos(angles), np.sin(angles)), 1)
    r = CENTRE + 700.0 * out
    return InitialPlacement(r, _unit(-out), CENTRE - 700.0 * out), {}


def simulate(config: RunConfig, initial: InitialPlacement, steps: int | None = None):
    """Run in memory: ``(states table with destinations, final coupling)``."""
    from bridge.analysis.runs import states_from_arrays

    coupling = kinematic_world(config, initial=initial)
    rows: list = []
    try:
        for _ in range(config.steps if steps is None else steps):
            rec = coupling.step()
            rows.append(
                (
                    np.full(len(rec.ids), rec.step),
                    rec.ids.astype(str),
                    rec.r,
                    rec.heading,
                    rec.v,
                    rec.dest,
                )
            )
    finally:
        coupling.close()
    cols = [np.concatenate(c) for c in zip(*rows, strict=True)]
    w = config.world
    return states_from_arrays(*cols, length=w.car_length, width=w.car_width), coupling


def side_of(states: pd.DataFrame, car: str, other: str) -> str:
    """The side ``car`` kept to at its closest approach to ``other`` (or ``none``)."""
    from bridge.analysis.encounters import encounters, pair_steps

    enc = encounters(pair_steps(states), 0, int(states["frame"].max()))
    a, b = sorted((car, other))
    e = enc[(enc["a"] == a) & (enc["b"] == b)]
    if e.empty:
        return "none"
    e = e.loc[e["min_distance"].idxmin()]
    return str(e["side_a"] if car == a else e["side_b"])


def mirror_network(W: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The mirror image of a network: it steers right wherever the original steers left.

    The inputs (phi1..phi4) are invariant under reflections, and the output w2 is the
    lateral component in the car's frame, so negating the receiver row of w2 (weights
    and bias) gives exactly the mirrored behaviour (and the mirrored learning).

    Args:
        W: ``[..., 26, 28]``; b: ``[..., 26]``.
    """
    W, b = np.array(W, copy=True), np.array(b, copy=True)
    W[..., OUTPUT_ROW, :] *= -1.0
    b[..., OUTPUT_ROW] *= -1.0
    return W, b


def opposite_rule_networks(model: ModelConfig, seed: int) -> tuple[np.ndarray, np.ndarray, dict]:
    """Two networks pre-trained by an earlier encounter to pass on opposite sides.

    Pre-training: a fresh car (the trainee, car 0) meets an oncoming car on a line
    shifted by ``PRETRAIN_OFFSET`` to the trainee's right, so that evading it means
    keeping left; the run is the head-on geometry otherwise, for ``PRETRAIN_STEPS``
    steps. The trainee's parameters after the encounter (W, b; the hidden state is
    reset at every spawn) are the "left" network if it was measured to keep left; else
    the next offset is tried (then the next network seed). The "right" network is its
    mirror image (:func:`mirror_network`), i.e. exactly what the mirrored pre-training
    encounter would have taught.

    Returns:
        ``(W [2, 26, 28], b [2, 26], info)``: car 0 keeps left, car 1 keeps right; info
        says which offset and seed were used.
    """
    for k in range(4):
        for offset in PRETRAIN_OFFSET:
            r, heading, dest = _head_on(-offset)
            cfg = RunConfig(
                model, WorldConfig(n=2, size=SIZE), steps=PRETRAIN_STEPS, seed=seed + 1000 + k
            )
            states, coupling = simulate(cfg, InitialPlacement(r, heading, dest))
            if side_of(states, "0", "1") != "left":
                continue
            slot = coupling.population.slots_of(["0"])
            W0, b0 = coupling.population.W[slot][0], coupling.population.b[slot][0]
            W1, b1 = mirror_network(W0, b0)
            info = {
                "pretrain_offset": offset,
                "pretrain_seed": seed + 1000 + k,
                "pretrain_steps": PRETRAIN_STEPS,
            }
            return np.stack((W0, W1)), np.stack((b0, b1)), info
    raise ConfigError("pre-training found no encounter that taught keeping left")


def place_opposite_rules(model: ModelConfig, seed: int) -> tuple[InitialPlacement, dict]:
    W, b, info = opposite_rule_networks(model, seed)
    return InitialPlacement(*_head_on(), W=W, b=b), info


PRESETS: dict[str, Preset] = {
    p.name: p
    for p in (
        Preset("alone", "one car heading north, destination 1500 east", 1, 3000, place_alone),
        Preset("head-on", "two cars 1200 apart facing each other", 2, 2000, place_head_on),
        Preset(
            "head-on-opposite-rules",
            "head-on, networks pre-trained to opposite sides",
            2,
            2000,
            place_opposite_rules,
        ),
        Preset("three-way", "three cars whose paths cross at one point", 3, 2500, place_three_way),
    )
}


def get_preset(name: str) -> Preset:
    """The preset called ``name``; ConfigError naming the known ones otherwise."""
    from bridge.sim.benchmarks import BENCHMARKS  # the literature's layouts, run the same way

    known = {**PRESETS, **BENCHMARKS}
    try:
        return known[name]
    except KeyError:
        raise ConfigError(f"unknown preset {name!r} (known: {', '.join(known)})") from None


def preset_run(name: str, config: RunConfig) -> tuple[RunConfig, InitialPlacement, dict]:
    """A CLI run of a preset: its world (car size and arrival radius kept from
    ``config``), the initial placement and what the summary records about it."""
    p = get_preset(name)
    world = dataclasses.replace(config.world, n=p.n, size=SIZE, polygon=None)
    config = dataclasses.replace(config, world=world)
    initial, info = p.place(config.model, config.seed)
    return config, initial, {"preset": {"name": name, **info}}


def alignment(states: pd.DataFrame) -> pd.DataFrame:
    """Angle between each car's heading (the direction of its velocity whenever it moves)
    and the direction to its destination.

    Returns:
        DataFrame ``time, id, angle_deg, distance`` (degrees in [0, 180]).
    """
    import pandas as pd

    to = states[["dest_x", "dest_y"]].to_numpy() - states[["x", "y"]].to_numpy()
    v = states[["hx", "hy"]].to_numpy()
    cos = (to * v).sum(1) / np.maximum(np.hypot(*to.T) * np.hypot(*v.T), 1e-300)
    return pd.DataFrame(
        {
            "time": states["time"],
            "id": states["id"],
            "angle_deg": np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))),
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
    from bridge.analysis.runs import analyse, circulation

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
    import matplotlib.pyplot as plt

    from bridge.analysis.figures import draw_trajectories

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
    from bridge.analysis.encounters import encounters, pair_steps

    return encounters(pair_steps(states), 0, int(states["frame"].max()))


STABILISED = ModelConfig(inputs="log1p", grad_clip=1.0, lambda1=3e7, lambda2=3e7)


def readme_figures(directory, seed: int = 0) -> dict:
    """Run the four presets (their own lengths) with the paper's model and with the
    stabilised variant (MODEL.md), write ``preset-<name>.png`` and
    ``preset-<name>-stabilised.png`` into ``directory``; returns the outcomes."""
    from pathlib import Path

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    outcomes = {}
    for tag, model in (("", ModelConfig()), ("-stabilised", STABILISED)):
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
    import pandas as pd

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
