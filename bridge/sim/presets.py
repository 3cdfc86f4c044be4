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

The benchmarks of :mod:`bridge.sim.benchmarks` are presets too (:data:`BENCHMARKS`).
This module builds worlds only; what a preset run shows (its outcome, its figure) is
measured by :mod:`bridge.experiments.presets`.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from bridge.core import libm
from bridge.core.config import ModelConfig, OutputConfig, RunConfig, WorldConfig
from bridge.core.errors import ConfigError
from bridge.model.network import N_HIDDEN
from bridge.sim import benchmarks, rooms
from bridge.sim.coupling import Coupling
from bridge.sim.layout import InitialPlacement, Layout
from bridge.sim.rooms import Walled
from bridge.sim.standalone import kinematic_world

SIZE = 5000.0
CENTRE = np.array([2500.0, 2500.0])
HALF_GAP = 600.0  # head-on: each car starts this far from the meeting point
BEYOND = 1500.0  # head-on: destinations this far past the meeting point
PRETRAIN_OFFSET = (80.0, 120.0, 160.0, 200.0)  # lateral offsets tried when pre-training
PRETRAIN_STEPS = 1400
#: the walled benchmark worlds' hold (model units: one car length): the pick of the
#: study's round 4 (bridge.experiments.study_walls_4), by the rule fixed there (RULE)
WALLED_ROUTE_HOLD = 260.0
OUTPUT_ROW = N_HIDDEN + 1  # receiver of w2, the lateral output in the car's frame
#: a lateral offset within this share of the distance (at least 1) is no side: the
#: tolerance of the passing side in :mod:`bridge.analysis.encounters`
SIDE_TOLERANCE = 1e-9


@dataclass(frozen=True)
class Preset:
    """One encounter set-up.

    Attributes:
        name: the ``--preset`` name.
        description: one line.
        n: number of cars.
        fixed_steps: a run length that shows the whole encounter, or None: a walled
            world's, from its routes (:attr:`steps`).
        place: ``(model, seed) -> (InitialPlacement, info)``; info goes to the summary.
        walls: a walled world's polygon and obstacles (:mod:`bridge.sim.rooms`), or None:
            the paper's square, unwalled.
        route_hold: the world's own ``route_hold`` (model units), where the run's
            :class:`~bridge.core.config.WorldConfig` leaves it None.
    """

    name: str
    description: str
    n: int
    fixed_steps: int | None
    place: Callable[[ModelConfig, int], tuple[InitialPlacement, dict]]
    walls: Walled | None = None
    route_hold: float = 0.0

    @property
    def steps(self) -> int:
        """The run length: :attr:`fixed_steps`, or a walled world's
        :func:`walled_steps`, worked out on first use (routing is no start-up's work)."""
        return self.fixed_steps if self.fixed_steps is not None else walled_steps(self.name)

    def world(self, base: WorldConfig | None = None) -> WorldConfig:
        """The preset's world: ``base``'s car, arrival radius and ``route_hold`` (default
        ones; the preset's own hold where ``base`` leaves it None), its own n and
        geometry."""
        base = base or WorldConfig()
        hold = self.route_hold if base.route_hold is None else base.route_hold
        if self.walls is None:
            geometry = dict(size=SIZE, polygon=None, obstacles=())
        else:
            w = self.walls
            geometry = dict(polygon=w.polygon, obstacles=w.obstacles, walls=True)
        return dataclasses.replace(base, n=self.n, route_hold=hold, **geometry)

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
    out = libm.unit(angles)
    r = CENTRE + 700.0 * out
    return InitialPlacement(r, _unit(-out), CENTRE - 700.0 * out), {}


def simulate_arrays(
    config: RunConfig, initial: InitialPlacement, steps: int | None = None
) -> tuple[dict[str, np.ndarray], Coupling]:
    """Run in memory, every step recorded.

    Returns:
        ``(arrays, final coupling)``; arrays ``step`` ``[m]`` (int), ``ids`` ``[m]``
        (str), ``r, heading, v, dest`` ``[m, 2]`` (model units), one row per car and
        step, in step order.
    """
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
    return dict(zip(("step", "ids", "r", "heading", "v", "dest"), cols, strict=True)), coupling


def _side(cross: float, distance: float) -> str:
    if abs(cross) <= SIDE_TOLERANCE * max(distance, 1.0):
        return "none"
    return "left" if cross < 0 else "right"


def side_kept(arrays: dict[str, np.ndarray], car: str, other: str, world: WorldConfig) -> str:
    """The side ``car`` kept to at its closest approach to ``other`` (or ``none``), from
    :func:`simulate_arrays`' arrays: the passing side of :mod:`bridge.analysis.encounters`
    for that one pair, computed the same way on the same numbers.

    Of the pair's encounters (runs of consecutive steps with the centres within reach, two
    car lengths, at least the car's diagonal), the one of the closest approach; the side is
    read in the car's direction of travel over the encounter when the other comes
    abreast, else with its heading at closest approach.
    """
    a, b = sorted((car, other))
    sign = 1.0 if car == a else -1.0  # the pair's geometry is read from a to b
    _, frame = np.unique(arrays["step"], return_inverse=True)
    ids, r, heading = arrays["ids"], arrays["r"], arrays["heading"]
    ia, ib = np.flatnonzero(ids == a), np.flatnonzero(ids == b)
    _, ka, kb = np.intersect1d(frame[ia], frame[ib], assume_unique=True, return_indices=True)
    ia, ib = ia[ka], ib[kb]
    d = r[ib] - r[ia]
    reach = max(2.0 * world.car_length, float(np.hypot(world.car_length, world.car_width)))
    near = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] <= reach * reach
    if not near.any():
        return "none"
    ia, ib, d, frame = ia[near], ib[near], d[near], frame[ia[near]]
    dist = np.hypot(d[:, 0], d[:, 1])
    j = int(np.argmin(dist))  # the first closest row: the encounter of the closest approach
    gap = np.flatnonzero(np.diff(frame) > 1)
    lo = int(gap[gap < j][-1] + 1) if (gap < j).any() else 0
    hi = int(gap[gap >= j][0]) if (gap >= j).any() else len(frame) - 1
    own = ia if car == a else ib
    h = heading[own[j]]
    near_side = _side(sign * (h[0] * d[j, 1] - h[1] * d[j, 0]), dist[j])
    u = r[own[hi]] - r[own[lo]]
    u = u / max(float(np.hypot(u[0], u[1])), 1e-300)
    rows = slice(lo, hi + 1)
    along = sign * (u * d[rows]).sum(1)
    cross = sign * (u[0] * d[rows, 1] - u[1] * d[rows, 0])
    ahead = along > 0
    flips = np.flatnonzero(ahead[1:] != ahead[:-1]) + 1
    if not len(flips):
        return near_side
    k = int(flips[0])
    pick = k - 1 if abs(along[k - 1]) < abs(along[k]) else k
    return _side(cross[pick], dist[lo + pick])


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
    reset at every spawn) are the "left" network if it was measured to keep left
    (:func:`side_kept`); else the next offset is tried (then the next network seed). The
    "right" network is its mirror image (:func:`mirror_network`), i.e. exactly what the
    mirrored pre-training encounter would have taught.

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
            arrays, coupling = simulate_arrays(cfg, InitialPlacement(r, heading, dest))
            if side_kept(arrays, "0", "1", cfg.world) != "left":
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


def _benchmark(name: str, description: str, layout: Layout, walls: Walled | None = None) -> Preset:
    """A benchmark layout as a preset: the same layout for every model and seed, run for
    :func:`bridge.sim.benchmarks.steps_for` its longest trip (inside a walled world: its
    longest shortest path, :func:`walled_steps`)."""
    steps = None
    if walls is None:
        steps = benchmarks.steps_for(float(np.max(np.hypot(*(layout.dest - layout.r).T))))

    def place(model: ModelConfig, seed: int) -> tuple[Layout, dict]:
        return layout, {}

    hold = 0.0 if walls is None else WALLED_ROUTE_HOLD
    return Preset(name, description, len(layout), steps, place, walls, hold)


@functools.cache
def walled_steps(name: str) -> int:
    """A walled benchmark's run length: :func:`bridge.sim.benchmarks.steps_for` its
    longest shortest path inside the area (:func:`bridge.sim.rooms.longest_route`)."""
    p = BENCHMARKS[name]
    layout, _ = p.place(None, 0)
    return benchmarks.steps_for(rooms.longest_route(p.walls, layout))


#: the literature's layouts (:mod:`bridge.sim.benchmarks`) round the world's centre, and
#: the walled worlds (:mod:`bridge.sim.rooms`)
BENCHMARKS: dict[str, Preset] = {
    **{
        name: _benchmark(name, description, layout)
        for name, (description, layout) in benchmarks.layouts(CENTRE).items()
    },
    **{
        name: _benchmark(name, description, layout, walls)
        for name, (description, walls, layout) in rooms.worlds().items()
    },
}


def get_preset(name: str) -> Preset:
    """The preset (or benchmark) called ``name``; ConfigError naming the known ones
    otherwise."""
    known = {**PRESETS, **BENCHMARKS}
    try:
        return known[name]
    except KeyError:
        raise ConfigError(f"unknown preset {name!r} (known: {', '.join(known)})") from None


def preset_run(name: str, config: RunConfig) -> tuple[RunConfig, InitialPlacement, dict]:
    """A CLI run of a preset: its world (car size and arrival radius kept from
    ``config``), the initial placement and what the summary records about it."""
    p = get_preset(name)
    config = dataclasses.replace(config, world=p.world(config.world))
    initial, info = p.place(config.model, config.seed)
    return config, initial, {"preset": {"name": name, **info}}
