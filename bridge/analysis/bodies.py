"""What an FCD's bodies are: each type's length and width, the learners, the persons.

An FCD file says only each body's type. :func:`fcd_bodies` finds the sizes, in this
order:

1. ``car_length`` and ``car_width`` given (``--car-length``, ``--car-width``): every body
   that size, in the FCD's units;
2. the FCD sits in a run folder (``summary.json`` beside it): a standalone run's world
   car (model units, every body a learner); a SUMO run's scenario (a ``.sumocfg`` in the
   folder, else the summary's ``scenario``) as in 3, its learners the summary's
   ``policy_of_type`` types;
3. a ``.sumocfg`` named: the vTypes of its route and additional files (metres; a vType
   without length or width gets its vClass's, :data:`bridge.analysis.fcd.VCLASS_SIZES`),
   SUMO's built-in types and the vTypes of ``vtypes`` files;
4. else SUMO's built-in types and the vTypes of ``vtypes`` files.

Learners: the types with a ``bridge.*`` parameter (:data:`bridge.sim.settings.PREFIX`,
the bridge's learning vTypes) and a run's ``policy_of_type`` types. Persons: SUMO's
``DEFAULT_PEDTYPE`` and every vType of vClass ``pedestrian``. A type no source defines
is refused (:meth:`Bodies.check`), never given a default size: a metres FCD must not get
the model's 260 x 140 car.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from bridge.analysis.fcd import (
    BUILTIN_TYPES,
    VCLASS_SIZES,
    read_summary,
    scan_vtypes,
    summary_world,
)
from bridge.core.errors import ConfigError
from bridge.sumo.files import read_sumocfg

METRES = "m (SUMO FCD, sizes of the vTypes)"
HOW = (
    "give its vType with --vtypes FILES or --sumocfg CFG, or every body's size with "
    "--car-length and --car-width"
)


@dataclass(frozen=True)
class Bodies:
    """Sizes and kinds of an FCD's bodies.

    Attributes:
        lengths, widths: a number for every body, or ``type -> value`` (FCD units).
        learners: the learner types, or None (every body is a learner).
        persons: the person types.
        car_length, car_width: the reference car (the learners' largest type, else SUMO's
            passenger car): encounters are within two car lengths, close ones within
            one; the time-to-collision distance is its width.
        unit: the FCD's length unit, for the figures.
        source: where the sizes come from, for errors.
    """

    lengths: Mapping[str, float] | float
    widths: Mapping[str, float] | float
    learners: frozenset[str] | None
    persons: frozenset[str]
    car_length: float
    car_width: float
    unit: str
    source: str

    def check(self, types, path) -> None:
        """Refuse types without a size (one line naming them and how to give them).

        Raises:
            ConfigError: some of ``types`` have no length or width.
        """
        if not isinstance(self.lengths, Mapping):
            return
        unknown = sorted(set(types) - set(self.lengths))
        if unknown:
            raise ConfigError(
                f"FCD {path}: no size for type(s) {', '.join(unknown)} (not in {self.source}): "
                + HOW
            )


def sumo_bodies(files, source: str, learner_types=()) -> Bodies:
    """:class:`Bodies` in metres: SUMO's built-in types and the vTypes of ``files``."""
    table = {**BUILTIN_TYPES}
    scanned, persons, learners = scan_vtypes(files)
    table.update(scanned)
    learners |= set(learner_types)
    mine = [table[t] for t in learners if t in table]
    car = max(mine) if mine else VCLASS_SIZES["passenger"]
    return Bodies(
        {t: v[0] for t, v in table.items()},
        {t: v[1] for t, v in table.items()},
        frozenset(learners),
        frozenset({"DEFAULT_PEDTYPE"} | persons),
        float(car[0]),
        float(car[1]),
        METRES,
        source,
    )


def cfg_files(cfg) -> tuple[Path, ...]:
    """The route and additional files of a ``.sumocfg``."""
    c = read_sumocfg(cfg)
    return c.route_files + c.additional_files


def run_bodies(folder: Path, vtypes=()) -> Bodies | None:
    """:class:`Bodies` of an FCD in a run folder (``summary.json``), or None for none.

    Raises:
        ConfigError: a SUMO run whose scenario is not found.
    """
    summary_path = folder / "summary.json"
    if not summary_path.is_file():
        return None
    summary = read_summary(summary_path)
    if summary.get("backend") != "sumo":
        world = summary_world(summary)
        length, width = float(world["car_length"]), float(world["car_width"])
        return Bodies(length, width, None, frozenset(), length, width, "model units", "")
    copied = sorted(folder.glob("*.sumocfg"))
    named = Path(str(summary.get("scenario", "")))
    found = copied[:1] or [p for p in (named, folder / named) if p.is_file()][:1]
    if not found:
        raise ConfigError(
            f"run folder {folder}: its scenario {named} is not found (run from the folder "
            f"it was started in, or name it: --sumocfg CFG)"
        )
    learners = tuple((summary.get("policy_of_type") or {}).keys())
    files = cfg_files(found[0]) + tuple(vtypes)
    return sumo_bodies(files, f"the vTypes of {found[0]}", learners)


def fcd_bodies(path, sumocfg=None, vtypes=(), car_length=None, car_width=None) -> Bodies:
    """The :class:`Bodies` of the FCD file ``path`` (the module docstring's order).

    Raises:
        ConfigError: only one of ``car_length``, ``car_width``; unreadable files.
    """
    if (car_length is None) != (car_width is None):
        raise ConfigError("give both --car-length and --car-width (every body's size)")
    if car_length is not None:
        learners = None
        if sumocfg is not None or vtypes:
            learners = sumo_bodies(cfg_files(sumocfg) if sumocfg else vtypes, "").learners
        length, width = float(car_length), float(car_width)
        return Bodies(length, width, learners, frozenset(), length, width, "FCD units", "")
    if sumocfg is None:
        run = run_bodies(Path(path).parent, vtypes)
        if run is not None:
            return run
    files = (cfg_files(sumocfg) if sumocfg is not None else ()) + tuple(vtypes)
    names = ", ".join(map(str, [sumocfg] if sumocfg else vtypes))
    source = f"SUMO's built-in types or the vTypes of {names}" if names else "SUMO's built-in types"
    return sumo_bodies(files, source)
