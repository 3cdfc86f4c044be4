"""A SUMO scenario (``.sumocfg`` + net, route and additional files) -> the run's config.

Pure parsing with ``xml.etree`` (no libsumo; the files through :mod:`bridge.sumo.files`,
the learners through :mod:`bridge.sumo.learners`): every bad input is found here, before
SUMO starts or an output is created, and reported as a :class:`ConfigError` naming the
file or the key.

Conventions (all SUMO-native, so ``sumo-gui -c`` opens the same files):

- the driving polygon is a ``<poly type="bridge.driving" shape="x,y x,y ...">`` in an
  additional file (metres, net coordinates);
- a ``<vType>`` with at least one ``<param key="bridge.KEY" value="...">`` is a *learning*
  type; every vehicle of it learns, every other vehicle and person is only sensed;
- the learning type's ``maxSpeed`` x ``step-length`` is one model length unit
  (:meth:`bridge.core.units.Scale.sumo`); every ``bridge.*`` value is in model units;
- the seed is ``--seed``, else the sumocfg's ``<seed>``, else SUMO's own default 23423
  (so a plain ``sumo -c`` of the same files draws the same numbers);
- ``<param key="bridge.preset" value="NAME"/>`` on the learning vType replaces the random
  first spawn by the encounter preset NAME of :mod:`bridge.sim.presets` (same positions,
  headings, destinations and networks as ``bridge kinematic --preset NAME``);
- per learning ``<vehicle>``, ``<trip>`` or ``<flow>``, its own layout
  (:class:`~bridge.sumo.learners.LearnerLayout`, a row of a keyed
  :class:`~bridge.sim.layout.Layout`): ``bridge.start`` ``"x,y"``, ``bridge.heading``
  ``"x,y"`` (any non-zero length), ``bridge.goals`` ``"x,y x,y ..."`` (model units, the
  polygon's frame divided by the unit) and optionally ``bridge.on_arrival`` (``redraw``
  the default, ``next``, ``stop``, ``leave``). Every learner has one or none does; starts
  and goals lie in the driving polygon. Each applies when its vehicle departs (every
  vehicle of a flow gets the flow's); a learner whose start is taken waits on the depot
  until it is free;
- ``bridge.stay`` per vehicle or flow: seconds before the learner leaves.

The standalone world (``bridge kinematic --scenario``) replays the learners' departures
(:func:`scenario_departures`, :class:`bridge.sim.departures.Departures`).
"""

from __future__ import annotations

import math
import secrets
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bridge.core.config import (
    CAR_EXTENTS,
    CAR_LAMBDAS,
    ModelConfig,
    OutputConfig,
    PolicyConfig,
    RunConfig,
    WorldConfig,
    scaled_to_car,
)
from bridge.core.errors import ConfigError, checked
from bridge.core.units import (
    PAPER_CAR_LENGTH,
    PASSING_DISTANCE_FACTOR,
    Scale,
    lambda_from_paper,
    passing_distance,
)
from bridge.core.variants import get_variant
from bridge.core.world import Polygon
from bridge.policies.registry import get_spec
from bridge.sim.departures import Departures, LearnerEntry
from bridge.sim.layout import Layout
from bridge.sim.presets import get_preset
from bridge.sim.settings import (
    KEYS,
    PREFIX,
    checked_section,
    convert,
    parse_sets,
    section,
    typed,
)
from bridge.sim.substeps import chosen_substeps, regime_notes, substep_output
from bridge.sumo.depot import has_learners
from bridge.sumo.files import (
    ROUTE_STEPS_S,
    SUMO_DEFAULT_SEED,
    SumoConfig,
    checked_route,
    marked,
    net_location,
    parse_data,
    parse_xml,
    poly_points,
    read_bytes,
    read_sumocfg,
    typed_polys,
    vehicles,
)
from bridge.sumo.learners import (
    LearnerLayout,
    LearnerType,
    check_distributions,
    count_learners,
    learning_types,
    mixed_distributions,
    vehicle_params,
)
from bridge.sumo.obstacles import building_polys, check_simple, read_obstacles, world_obstacles
from bridge.sumo.sensing import check_reach, default_sense_m

DRIVING_POLY_TYPE = "bridge.driving"
DEFAULT_STEPS = 10000
#: SUMO's steps before the model's first: the learners' departure onto the depot, then the
#: step that makes their spawns visible (the backend's start and ``commit``)
WARM_UP_STEPS = 2
#: what :attr:`SumoRun.seed_from` says of each origin of the seed
SEED_FROM = ("--seed", "sumocfg", "SUMO's default", "drawn: the sumocfg's <random>")

# lambda_units: "model" (lambda1, lambda2 as given) or "paper" (given for the paper's
# 260-unit car, rescaled by this scenario's car length, x k^3)
LAMBDA_UNITS = ("model", "paper")


def _policy_key(key: str) -> bool:
    """Keys that may differ between learning types (each type its own policy)."""
    return key == "policy" or key not in KEYS


@dataclass(frozen=True)
class Scenario:
    """What the bridge needs to know of a SUMO scenario before starting SUMO.

    Attributes:
        config_file: the ``.sumocfg``.
        net_file, route_files, additional_files: resolved paths.
        step_length: s. begin, end: s (end None when not set).
        seed: the sumocfg's seed, or None.
        random: the sumocfg's ``<random>`` (SUMO would seed itself from the clock).
        demand_scale: the sumocfg's ``<scale>`` (SUMO scales the learners too).
        polygon_m: driving polygon vertices in metres ``((x, y), ...)``.
        polygon_source: ``"<file>: poly '<id>'"`` for messages.
        learner: the learning type (several must agree; the first is kept).
        learner_type_ids: every learning vType id.
        n_learners: learning vehicles the route files define (vehicles, trips and the
            ``number`` of flows; flows without ``number`` are not counted).
        net_location: the net's ``<location>`` attributes ``((name, value), ...)``.
        net_boundary: its ``convBoundary`` (xmin, ymin, xmax, ymax), m.
        net_edges: its (non-internal) edge ids.
        net_attributes: its ``<net>`` element's attributes ``((name, value), ...)``
            (``version``, ``walkingareas``, ``lefthand`` ...), which SUMO reads from the
            last net file it loads: the depot's net repeats them.
        learners: every learning type.
        layouts: the learners' own layouts (``bridge.start``, ``heading``, ``goals``,
            ``on_arrival`` per vehicle or flow), in file order; empty: random first spawns.
        entries: every learning vehicle, trip and flow (departure and stay), in file order.
        obstacles: the ``bridge.obstacle`` polygons (m, :mod:`bridge.sumo.obstacles`).
        building_polys: the ``<poly>`` elements of buildings, read with ``bridge.buildings``.
        learner_files: the route and additional files that define a learner or a learning
            vType (:func:`bridge.sumo.depot.has_learners`): the depot rewrites these and
            hands SUMO the others as they are, unread a second time.
    """

    config_file: Path
    net_file: Path
    route_files: tuple[Path, ...]
    additional_files: tuple[Path, ...]
    step_length: float
    begin: float
    end: float | None
    seed: int | None
    polygon_m: tuple[tuple[float, float], ...]
    polygon_source: str
    learner: LearnerType
    learner_type_ids: tuple[str, ...]
    n_learners: int
    net_location: tuple[tuple[str, str], ...] = ()
    net_boundary: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    net_edges: frozenset[str] = frozenset()
    net_attributes: tuple[tuple[str, str], ...] = ()
    learners: tuple[LearnerType, ...] = ()
    layouts: tuple[LearnerLayout, ...] = ()
    entries: tuple[LearnerEntry, ...] = ()
    obstacles: tuple = ()
    building_polys: tuple = ()
    learner_files: frozenset[Path] = frozenset()
    random: bool = False
    demand_scale: float = 1.0

    @property
    def scale(self) -> Scale:
        """Model units in SI, for model time step ``eps = 1`` (see :meth:`scale_for`)."""
        return Scale.sumo(self.learner.max_speed, self.step_length)

    def scale_for(self, eps: float, substeps: int = 1) -> Scale:
        """Model units in SI for model time step ``eps``, ``substeps`` model steps per SUMO
        step (one model step: step-length / substeps)."""
        return Scale.sumo(self.learner.max_speed, self.step_length, eps * substeps)


@dataclass(frozen=True)
class SumoRun:
    """A parsed scenario with its resolved run configuration.

    Attributes:
        scenario: the scenario.
        config: model and world in model units, outputs, steps, seed.
        scale: model units in SI.
        stay: seconds a learner stays after its spawn before it leaves (None: forever).
        initial: the preset's :class:`~bridge.sim.coupling.InitialPlacement` (``bridge.preset``),
            for ``Coupling(initial=...)``; None: the random spawn.
        preset: what the summary records about the preset (``{"name": ..., ...}``) or None.
        lambdas: how lambda1, lambda2 were obtained (``{"units": "paper", "factor": k^3,
            "given": [l1, l2]}``), for the summary; None: as given, in model units.
        warnings: one line each, for the user (e.g. a passing distance far from the car).
        policy_of_type: each learning vType's policy (``bridge.policy``).
        seed_from: where the seed came from, one of :data:`SEED_FROM`.
        substeps, substeps_auto: model steps per SUMO step (``bridge.substeps``), and
            whether ``auto`` chose them (:func:`bridge.sim.substeps.auto_substeps`).
        trace_substeps: the trace keeps every model step (``bridge.trace_substeps``);
            else ``config.output.trace_every`` counts SUMO steps.
        sense_m: the sensing reach, m (``bridge.sense``; default
            :func:`bridge.sumo.sensing.default_sense_m`); None: every body (``all``).
    """

    scenario: Scenario
    config: RunConfig
    scale: Scale
    stay: float | None
    initial: object = None
    preset: dict | None = None
    lambdas: dict | None = None
    warnings: tuple[str, ...] = ()
    policy_of_type: dict | None = None
    seed_from: str = SEED_FROM[2]
    substeps: int = 1
    substeps_auto: bool = False
    trace_substeps: bool = False
    sense_m: float | None = None

    def assign(self, type_of):
        """``Coupling(assign=...)`` from ``type_of(ids) -> vType ids``, or None when one
        policy drives every learner."""
        of = self.policy_of_type or {}
        if len(set(of.values())) <= 1:
            return None
        return lambda ids: [of[t] for t in type_of(ids)]


# -- the scenario ----------------------------------------------------------------------


def load_scenario(path: str | Path) -> Scenario:
    """Parse and validate a ``.sumocfg`` and the files it names.

    Raises:
        ConfigError: naming the file (and element or key) of any bad input.
    """
    cfg = read_sumocfg(path)
    net, net_root = _read_net(cfg)
    location, boundary = net_location(net_root, net)
    trees = _read_trees(cfg)
    step_length = cfg.number("step-length", 1.0, positive=True)
    begin = cfg.number("begin", 0.0)
    end = cfg.number("end", None)
    seed, random, scale = cfg.seed(), cfg.flag("random"), cfg.scale()
    polygon, source = _driving_polygon(trees, cfg.path, location)
    _check_inside(polygon, source, boundary, net)
    types = _learning_types(trees, cfg.path)
    ids = tuple(t.id for t in types)
    learning = set(ids)
    layouts, entries = vehicle_params(trees, learning)
    return Scenario(
        config_file=cfg.path,
        net_file=net,
        route_files=cfg.route_files,
        additional_files=cfg.additional_files,
        step_length=step_length,
        begin=begin,
        end=end,
        seed=seed,
        random=random,
        demand_scale=scale,
        polygon_m=polygon,
        polygon_source=source,
        learner=types[0],
        learner_type_ids=ids,
        n_learners=count_learners(trees, learning),
        net_location=tuple(location.items()),
        net_boundary=boundary,
        net_edges=frozenset(
            e.get("id", "") for e in net_root.iter("edge") if e.get("function") != "internal"
        ),
        # (namespaced: xsi's schema location, no network attribute)
        net_attributes=tuple((k, v) for k, v in net_root.attrib.items() if k[0] != "{"),
        learners=tuple(types),
        layouts=layouts,
        entries=entries,
        obstacles=read_obstacles(trees, polygon, source, location),
        building_polys=building_polys(trees),
        learner_files=frozenset(p for p, root in trees if has_learners(root, learning)),
    )


def _read_net(cfg: SumoConfig):
    """``(path, root element)`` of the scenario's one net file."""
    if len(cfg.net_files) != 1:
        raise ConfigError(f"sumocfg {cfg.path}: needs exactly one net-file")
    net = cfg.net_files[0]
    root = parse_xml(net, "net-file")
    if root.tag != "net":
        raise ConfigError(f"net-file {net}: root element is <{root.tag}>, not <net>")
    return net, root


def _read_trees(cfg: SumoConfig) -> list:
    """``[(path, root element)]`` of the route files (each sorted as SUMO needs it), then
    the additional files; less the route files that hold nothing of the bridge's
    (:func:`~bridge.sumo.files.checked_route`: those are only scanned)."""
    begin = cfg.number("begin", 0.0)
    route_steps = cfg.number("route-steps", ROUTE_STEPS_S)
    routes = [(p, read_bytes(p, "route-file")) for p in cfg.route_files]
    additional = [(p, parse_xml(p, "additional-file")) for p in cfg.additional_files]
    roots = [parse_data(p, d, "route-file") if marked(d) else None for p, d in routes]
    found = [(p, r) for (p, _), r in zip(routes, roots, strict=True) if r is not None]
    named = {t.id for t in learning_types(found + additional)}
    named |= set(mixed_distributions(found + additional, named))
    trees = [
        (path, root)
        for (path, data), given in zip(routes, roots, strict=True)
        if (root := checked_route(path, data, given, named, begin, route_steps)) is not None
    ]
    return trees + additional


def _learning_types(trees, cfg: Path) -> list[LearnerType]:
    """The learning vTypes, at least one, each with vehicles; all with the same maxSpeed
    and model params (one model per run: only their policies may differ)."""
    types = learning_types(trees)
    if not types:
        raise ConfigError(
            f"sumocfg {cfg}: no learning vehicle type (a <vType> with a "
            f'<param key="{PREFIX}..."> in its route or additional files)'
        )
    first = types[0]

    def model_params(t):
        return {k: v for k, v in t.params if not _policy_key(k)}

    for other in types[1:]:
        if other.max_speed != first.max_speed or model_params(other) != model_params(first):
            raise ConfigError(
                f"{other.file}: learning vType '{other.id}' differs from '{first.id}' in "
                "maxSpeed or bridge.* params other than the policy's (one model per run)"
            )
    check_distributions(trees, {t.id for t in types})
    for t in types:
        if not any(vehicles(trees, {t.id})):
            raise ConfigError(
                f"{t.file}: learning vType '{t.id}' has no vehicles (no <vehicle>, <trip> or "
                f'<flow> with type="{t.id}" in the route files)'
            )
    return types


# -- the driving polygon ---------------------------------------------------------------


def _driving_polygon(trees, cfg: Path, location) -> tuple[tuple[tuple[float, float], ...], str]:
    """The one ``<poly type="bridge.driving">`` (m; a geo shape through the net's
    ``location``: ``poly_points``) and ``"<file>: poly '<id>'"``."""
    found = typed_polys(trees, DRIVING_POLY_TYPE)
    if not found:
        raise ConfigError(
            f'sumocfg {cfg}: no driving polygon (a <poly type="{DRIVING_POLY_TYPE}"> in an '
            "additional file)"
        )
    if len(found) > 1:
        (p1, e1), (p2, e2) = found[:2]
        raise ConfigError(
            f"{p2}: a second driving polygon '{e2.get('id')}' (the first is '{e1.get('id')}' "
            f"in {p1})"
        )
    path, el = found[0]
    where = f"{path}: poly '{el.get('id')}'"
    points = poly_points(el.get("shape", ""), el.get("geo", "false"), location, where)
    check_simple(points, where)
    Polygon.from_points(points, what=where)  # < 3 points, non-finite, zero area
    return points, where


def _check_inside(points, where: str, boundary, net: Path) -> None:
    """The driving polygon must lie within the net's boundary: a polygon drawn in other
    coordinates (netconvert shifts a net unless offset.disable-normalization) would
    otherwise run without a word, far from every road."""
    x0, y0, x1, y1 = boundary
    tol = 1e-6 * max(1.0, x1 - x0, y1 - y0)
    for k, (x, y) in enumerate(points):
        if not (x0 - tol <= x <= x1 + tol and y0 - tol <= y <= y1 + tol):
            raise ConfigError(
                f"{where}: point {k + 1} ({x:g}, {y:g}) lies outside the net's boundary "
                f"({x0:g}, {y0:g}) - ({x1:g}, {y1:g}) of {net}; give net coordinates"
            )


# -- the run configuration -------------------------------------------------------------


def resolve(
    scenario: Scenario,
    overrides: list[str] = (),
    seed: int | None = None,
    steps: int | None = None,
    output: OutputConfig | None = None,
) -> SumoRun:
    """The run configuration: vType params, then ``--set`` overrides, then the defaults.

    Args:
        scenario: from :func:`load_scenario`.
        overrides: ``key=value`` strings (``--set``).
        seed: ``--seed`` (default: the sumocfg's seed, else SUMO's default 23423).
        steps: ``--steps``, SUMO steps after the :data:`WARM_UP_STEPS` (default: SUMO
            ends at the sumocfg's ``<end>``, (end - begin) / step-length - 2; without an
            ``<end>``, 10000).
        output: output settings.
    """
    chosen = _chosen(scenario.learner, overrides)
    model = _model(chosen)
    lt = scenario.learner
    k, auto, per_model = chosen_substeps(chosen, lt.max_speed, scenario.step_length, lt.length)
    scale = scenario.scale_for(model.eps, k)
    length = scenario.learner.length / scale.metres
    width = scenario.learner.width / scale.metres
    model, lambdas = _lambda_units(model, chosen, length)
    notes = regime_notes(lt, scenario.step_length, length, k) + _passing_notes(
        model, length, paper=lambdas is not None
    )
    world = _world(scenario, chosen, scale.metres, length, width)
    stay = chosen.get("stay", (None, ""))[0]
    if stay is not None and stay <= 0:
        raise ConfigError(f"{chosen['stay'][1]}: must be > 0 seconds, got {stay:g}")
    seed, seed_from = _seed(scenario, seed)
    if steps is None:
        steps = DEFAULT_STEPS
        if scenario.end is not None:  # SUMO ends at the sumocfg's <end>, as plain SUMO
            total = int(round((scenario.end - scenario.begin) / scenario.step_length))
            steps = max(0, total - WARM_UP_STEPS)
    policy, policy_of_type = _policies(scenario, overrides)
    output = substep_output(output or OutputConfig(), k, per_model)
    config = checked(
        lambda: RunConfig(model, world, output, steps=steps * k, seed=seed, policy=policy),
        "run",
    )
    initial, preset = _initial(scenario, config, chosen)
    return SumoRun(
        scenario,
        config,
        scale,
        stay,
        initial,
        preset,
        lambdas=lambdas,
        warnings=tuple(notes),
        policy_of_type=policy_of_type,
        seed_from=seed_from,
        substeps=k,
        substeps_auto=auto,
        trace_substeps=per_model,
        sense_m=_sense(chosen, model, scale),
    )


def _sense(chosen: dict, model: ModelConfig, scale: Scale) -> float | None:
    """The sensing reach (m; None: every body): ``bridge.sense``, else the model's default
    (:func:`bridge.sumo.sensing.default_sense_m`)."""
    if "sense" not in chosen:
        return default_sense_m(model, scale)
    return check_reach(*chosen["sense"])


def _seed(scenario: Scenario, seed: int | None) -> tuple[int, str]:
    """``(seed, where it came from)``: ``--seed``, else one drawn for a sumocfg asking
    SUMO for ``<random>`` (which SUMO would take from the clock and tell no one; drawn
    here, it is recorded and ``--seed`` repeats the run), else the sumocfg's, else SUMO's
    own default (a sumocfg without ``<seed>`` runs under it in plain SUMO)."""
    if seed is not None:
        return seed, SEED_FROM[0]
    if scenario.random:
        return secrets.randbelow(2**31), SEED_FROM[3]
    if scenario.seed is not None:
        return scenario.seed, SEED_FROM[1]
    return SUMO_DEFAULT_SEED, SEED_FROM[2]


def _chosen(lt: LearnerType, overrides) -> dict[str, tuple[object, str]]:
    """key -> (typed value, origin): the learning vType's params, then ``--set``'s. An
    ``output`` key (``on_diverge``) is the command's: refused as a vType param, where it
    would mean nothing."""
    params = [(k, v, f"{lt.file}: vType '{lt.id}' param {PREFIX}{k}") for k, v in lt.params]
    for key, _, origin in params:
        if section(key) == "output":
            raise ConfigError(
                f"{origin}: a run's option, not a scenario's (give --{key.replace('_', '-')})"
            )
    return typed(params + parse_sets(list(overrides)))


def _model(chosen: dict) -> ModelConfig:
    """The model section: each chosen model value checked alone (so the message names
    its origin), then all together, then the variant (``bridge.variant``) over them."""
    model_kw = checked_section(chosen, "model", lambda k, v: ModelConfig(**{k: v}))
    model = checked(lambda: ModelConfig(**model_kw), "model parameters")
    if "variant" in chosen:
        # a named option set (bridge.core.variants) over the vType's values; --set values of
        # the same options must agree with it
        name, origin = chosen["variant"]
        given = {
            k: v for k, (v, o) in chosen.items() if o.startswith("--set") and section(k) == "model"
        }
        model = checked(lambda: get_variant(name).apply(model, given), origin)
    return model


def _lambda_units(model: ModelConfig, chosen: dict, length: float):
    """``(model, lambdas)``: with ``lambda_units=paper`` the values given for the paper's
    car rescaled to one ``length`` units long: lambda1, lambda2 and every kind's own
    lambdas (``vehicle_lambda1``, ..., ``wall_lambda2``: MODEL.md section 15) by (length /
    260)^3, the extents (``extent``, ``vehicle_extent``, ...) by length / 260
    (``bridge.core.config.scaled_to_car``); else those a variant (``bridge.variant``) sets,
    which are given for the paper's car too, the scenario's own as given; and what the
    summary records of it (None where nothing was rescaled)."""
    units, units_origin = chosen.get("lambda_units", ("model", ""))
    if units not in LAMBDA_UNITS:
        raise ConfigError(f"{units_origin}: {units!r} is not one of {', '.join(LAMBDA_UNITS)}")
    factor = lambda_from_paper(1.0, length)
    if units == "paper":
        given = [model.lambda1, model.lambda2]
        return scaled_to_car(model, length), {"units": "paper", "factor": factor, "given": given}
    if "variant" not in chosen or math.isclose(length, PAPER_CAR_LENGTH, rel_tol=1e-9):
        return model, None
    name = chosen["variant"][0]
    names = [k for k, _ in get_variant(name).options if k in (*CAR_LAMBDAS, *CAR_EXTENTS)]
    record = {"units": "model", "variant": name, "factor": factor, "scaled": names}
    return scaled_to_car(model, length, names), record


def _passing_notes(model: ModelConfig, length: float, paper: bool) -> list[str]:
    """A warning per lambda whose passing distance is far from the car's length."""
    hint = ""
    if not paper:
        hint = (
            "; for the paper's lambda in this scenario's units use --set lambda_units=paper "
            f"(x (car length / {PAPER_CAR_LENGTH:g})^3 = {lambda_from_paper(1.0, length):.3g})"
        )
    notes = []
    for name in ("lambda1", "lambda2"):
        d = passing_distance(getattr(model, name))
        if d > 0 and not length / PASSING_DISTANCE_FACTOR <= d <= length * PASSING_DISTANCE_FACTOR:
            notes.append(
                f"{name} = {getattr(model, name):.3g} gives a passing distance {name}^(1/3) = "
                f"{d:.3g} units against a car {length:.3g} units long (more than "
                f"{PASSING_DISTANCE_FACTOR:g}x off)" + hint
            )
    return notes


def _world(scenario: Scenario, chosen: dict, metres: float, length: float, width: float):
    """The world section in model units (``metres``: one unit in m): the polygon, the
    learners' size and count, the chosen world values, each checked alone first."""
    polygon = tuple((x / metres, y / metres) for x, y in scenario.polygon_m)
    base = dict(n=max(1, scenario.n_learners), polygon=polygon, car_length=length, car_width=width)
    base["obstacles"] = world_obstacles(scenario, chosen, metres)
    given = dict(chosen)
    radius = 0.5 * length  # bridge/model/MODEL.md: half a car length
    given.setdefault("arrival_radius", (radius, "default arrival_radius"))
    given.setdefault("route_hold", (0.0, "default route_hold"))
    world_kw = checked_section(given, "world", lambda k, v: WorldConfig(**{**base, k: v}))
    return checked(lambda: WorldConfig(**base, **world_kw), "world parameters")


def _initial(scenario: Scenario, config: RunConfig, chosen: dict):
    """``(initial placement, preset summary)``: the preset's (``bridge.preset``), else the
    learners' layouts, else ``(None, None)`` (random spawns)."""
    if "preset" in chosen:
        if scenario.layouts:
            raise ConfigError(
                f"{scenario.layouts[0].where}: {PREFIX}start and "
                f"{chosen['preset'][1]} exclude each other"
            )
        return _preset(scenario, config, *chosen["preset"])
    if scenario.layouts:
        return scenario_layout(scenario, config), None
    return None, None


def _policies(scenario: Scenario, overrides) -> tuple[PolicyConfig, dict[str, str]]:
    """The run's policy section and each learning vType's policy: ``bridge.policy`` per
    vType (default ``learned``), ``--set policy=NAME`` for every type; policy parameters
    from every type and ``--set``, which must agree where two types give one."""
    over = {k: (v, o) for k, v, o in parse_sets(list(overrides))}
    of_type, params = {}, {}
    for t in scenario.learners:
        origin = f"{t.file}: vType '{t.id}'"
        given = dict(t.params)
        name = over["policy"][0] if "policy" in over else given.get("policy", "learned")
        get_spec(name, over["policy"][1] if "policy" in over else f"{origin} param {PREFIX}policy")
        of_type[t.id] = name
        for key, text in t.params:
            if not _policy_key(key) or key == "policy":
                continue
            where = f"{origin} param {PREFIX}{key}"
            value = convert(key, text, where)
            if key in params and params[key][0] != value:
                raise ConfigError(
                    f"{where}: {value!r} differs from {params[key][1]} "
                    f"({params[key][0]!r}): one value per run"
                )
            params[key] = (value, where)
    for key, (text, origin) in over.items():
        if _policy_key(key) and key != "policy":
            params[key] = (convert(key, text, origin), origin)
    default = of_type[scenario.learner.id]
    typed = tuple(sorted((k, v) for k, (v, _) in params.items()))
    return PolicyConfig(default, typed), of_type


def _preset(scenario: Scenario, config: RunConfig, name: str, origin: str):
    """``bridge.preset``: the preset's initial placement, built by :mod:`bridge.sim.presets`
    from the resolved model and seed; its cars must match the scenario's learners and lie
    in its driving polygon (model units)."""
    p = checked(lambda: get_preset(name), origin)
    if scenario.n_learners != p.n:
        raise ConfigError(
            f"{origin}: preset {name!r} has {p.n} cars, the route files define "
            f"{scenario.n_learners} learning vehicles"
        )
    initial, info = p.place(config.model, config.seed)
    polygon = Polygon.from_points(config.world.vertices)
    points = np.concatenate((initial.r, initial.dest))
    if not polygon.contains(points).all():
        raise ConfigError(
            f"{origin}: preset {name!r} places cars or destinations outside "
            f"{scenario.polygon_source} (it needs the paper's 5000-unit square: 100 m at "
            "maxSpeed x step-length = 0.02 m)"
        )
    return initial, {"name": name, **info}


# -- layouts and departures ------------------------------------------------------------


def scenario_layout(scenario: Scenario, config: RunConfig) -> Layout:
    """The keyed :class:`~bridge.sim.layout.Layout` of a scenario's per-vehicle and per-flow
    ``bridge.start``, ``heading``, ``goals`` and ``on_arrival`` (model units), one row per
    vehicle or flow in file order: each row applies when its vehicle (every vehicle of its
    flow) departs, in either backend.

    Raises:
        ConfigError: naming the file, vehicle and param of a start or goal outside the
            driving polygon.
    """
    polygon = Polygon.from_points(config.world.vertices)
    for lay in scenario.layouts:
        for key, points in (("start", [lay.start]), ("goals", lay.goals)):
            inside = polygon.contains(np.array(points, dtype=np.float64))
            if not inside.all():
                x, y = points[int(np.argmin(inside))]
                raise ConfigError(
                    f"{lay.where}: {PREFIX}{key} point ({x:g}, {y:g}) lies outside "
                    f"{scenario.polygon_source} (model units: the polygon is "
                    f"{_extent(config.world.vertices)})"
                )
    lays = scenario.layouts
    return Layout(
        np.array([lay.start for lay in lays], dtype=np.float64),
        np.array([lay.heading for lay in lays], dtype=np.float64),
        np.array([lay.goals[0] for lay in lays], dtype=np.float64),
        goals=tuple(np.array(lay.goals[1:], dtype=np.float64).reshape(-1, 2) for lay in lays),
        on_arrival=tuple(lay.on_arrival for lay in lays),
        ids=tuple(lay.id for lay in lays),
        flows=frozenset(lay.id for lay in lays if lay.flow),
    )


def scenario_departures(scenario: Scenario, stay: float | None = None) -> Departures:
    """When the scenario's learners enter the standalone world, as SUMO departs them.

    Args:
        scenario: from :func:`load_scenario`.
        stay: the run's ``bridge.stay`` (s, :attr:`SumoRun.stay`), for the learners
            without their own.

    Raises:
        ConfigError: a departure the standalone world cannot replay
            (:meth:`bridge.sim.departures.Departures.of`).
    """
    return Departures.of(scenario.entries, scenario.begin, scenario.step_length, stay)


def _extent(vertices) -> str:
    v = np.asarray(vertices, dtype=np.float64)
    (x0, y0), (x1, y1) = v.min(0), v.max(0)
    return f"({x0:g}, {y0:g}) - ({x1:g}, {y1:g})"
