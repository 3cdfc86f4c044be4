"""``bridge analyse``: the metrics table and figures of a run folder or an FCD file.

The figures and tables go to ``--out``, by default ``<run>/analysis`` for a run folder and
``<name>-analysis`` beside an FCD file ``<name>.<ext>``: ``loss.png`` (Fig. 2, a run
only), ``encounters.png`` (Fig. 1), ``trajectories.png`` (five cars or fewer),
``sides.png``, ``animation.gif`` (``--animate``), ``encounters.csv``, ``collisions.csv``
and ``metrics.json``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from bridge.analysis import figures as F
from bridge.analysis.encounters import passing_sides
from bridge.analysis.fcd import (
    DEFAULT_LENGTH,
    DEFAULT_WIDTH,
    fcd_centres,
    person_types,
    read_fcd,
    type_sizes,
)
from bridge.analysis.runs import Analysis, analyse, metrics_table, read_run, states_from_fcd
from bridge.core.errors import ConfigError
from bridge.experiments.options import AnalyseOptions
from bridge.experiments.presets import outcome
from bridge.model.metrics import TAU_WINDOW, fit_decay
from bridge.sim.recording import write_json


@dataclass(frozen=True)
class Subject:
    """What is analysed.

    Attributes:
        states: the states table (:data:`bridge.analysis.runs.STATE_COLUMNS`).
        trace: a run's trace, None for an FCD file.
        loss: a run's mean loss ``[T, 4]``, None for an FCD file.
        out: the folder the outputs go to.
        unit, time_unit: the lengths' and times' units, for the figures.
        label: the path, for titles.
        summary: a run's ``summary.json`` (empty for an FCD file).
        persons: SUMO FCD with the sizes of its vTypes: ``id -> is a person``; else None.
    """

    states: pd.DataFrame
    trace: pd.DataFrame | None
    loss: np.ndarray | None
    out: Path
    unit: str
    time_unit: str
    label: str
    summary: dict
    persons: pd.Series | None = None


def analyse_command(o: AnalyseOptions) -> int:
    """Print the metrics of a run folder or an FCD file and write its figures and tables."""
    s = read_subject(o)
    if s.states.empty:
        raise ConfigError(f"{o.path} holds no vehicle positions")
    an = analyse(s.states, s.trace)
    m = metrics(s, an)
    s.out.mkdir(parents=True, exist_ok=True)
    written = draw(s, an, o)
    an.encounters.to_csv(s.out / "encounters.csv", index=False)
    an.collisions.to_csv(s.out / "collisions.csv", index=False)
    preset = s.summary.get("preset")
    if preset:
        m["preset_outcome"] = outcome(preset["name"], s.states)
    write_json(s.out / "metrics.json", m)
    print(f"metrics of {s.label}")
    print(metrics_table(m))
    if preset:
        print(f"preset outcome: {json.dumps(m['preset_outcome'])}")
    for p in written:
        print(f"wrote {p}")
    return 0


def read_subject(o: AnalyseOptions) -> Subject:
    """A run folder or an FCD file as a :class:`Subject`; ConfigError for neither."""
    if o.path.is_dir():
        run = read_run(o.path)
        return Subject(
            run.states(),
            run.trace,
            run.mean_loss,
            o.out or o.path / "analysis",
            "model units",
            "steps",
            str(o.path),
            run.summary,
        )
    if o.path.is_file():
        return read_fcd_subject(o)
    raise ConfigError(f"no run folder or FCD file {o.path}")


def read_fcd_subject(o: AnalyseOptions) -> Subject:
    """An FCD file: SUMO's own FCD (every type a built-in one or one of ``--vtypes``) in
    metres with each type's size, any other with ``--car-length`` x ``--car-width``."""
    raw = read_fcd(o.path, net=o.net)
    sizes = None  # SUMO FCD: (type -> length, type -> width) in m
    if o.car_length is None and o.car_width is None:
        table = type_sizes(o.vtypes)
        unknown = sorted(set(raw["type"]) - set(table))
        if not unknown and len(raw):
            types = set(raw["type"])
            sizes = ({t: table[t][0] for t in types}, {t: table[t][1] for t in types})
        elif o.vtypes:
            files = ",".join(map(str, o.vtypes))
            raise ConfigError(
                f"FCD {o.path}: no vType for type(s) {', '.join(unknown)} in --vtypes {files}"
            )
    persons = None
    if sizes is not None:
        length, width = sizes
        unit = "m (SUMO FCD, sizes of the vTypes)"
        persons = raw.drop_duplicates("id").set_index("id")["type"].isin(person_types(o.vtypes))
    else:
        length = o.car_length if o.car_length is not None else DEFAULT_LENGTH
        width = o.car_width if o.car_width is not None else DEFAULT_WIDTH
        unit = "FCD units"
    states = states_from_fcd(fcd_centres(raw, length), length, width)
    out = o.out or o.path.parent / f"{o.path.name.split('.')[0]}-analysis"
    return Subject(states, None, None, out, unit, "FCD time", str(o.path), {}, persons)


def metrics(s: Subject, an: Analysis) -> dict:
    """The analysis' metrics, with the collision events by kind of an FCD's bodies, the
    contacts with SUMO's traffic a SUMO run counted, and the loss fit of a run."""
    m = dict(an.metrics)
    if s.persons is not None:
        kind = s.persons
        m["fcd_vehicles"], m["fcd_persons"] = int((~kind).sum()), int(kind.sum())
        col = an.collisions
        n_person = col["a"].map(kind).astype(int) + col["b"].map(kind).astype(int)
        for k, name in enumerate(("vehicle_vehicle", "vehicle_person", "person_person")):
            m[f"{name}_collision_events"] = int((n_person == k).sum())
    if s.summary.get("backend") == "sumo":
        # learner-SUMO contacts by kind, as the run counted them every step (the FCD
        # analysis above pairs the learners among themselves)
        sm = s.summary.get("metrics", {})
        for key in ("vehicle_collision_events", "person_collision_events"):
            if key in sm:
                m[key] = sm[key]
        for kind, n in (s.summary.get("sensed") or {}).items():
            m[f"sensed_{kind}"] = n
    if s.loss is not None and len(s.loss):
        fit = fit_decay(s.loss[:, 0])
        m["tau"] = fit.tau if fit.ok else math.nan
        m["tau_r2"] = fit.r2
        m["tau_fit"] = "ok" if fit.ok else f"no fit: {fit.reason}"
        plateau = s.loss[TAU_WINDOW:, 0]
        m["loss_plateau"] = float(plateau.mean()) if len(plateau) else math.nan
    return m


def draw(s: Subject, an: Analysis, o: AnalyseOptions) -> list[Path]:
    """The figures: the loss, the closest encounters, every trajectory (five cars or
    fewer), the passing sides of close encounters, and the animation if asked for."""
    written = []
    if s.loss is not None and len(s.loss) >= 10:
        written.append(F.loss_figure(s.loss, s.out / "loss.png", title=f"Mean loss of {s.label}"))
    enc = an.encounters
    pick = enc[enc["complete"]].sort_values("min_distance")
    if pick.empty:
        pick = enc.sort_values("min_distance")
    written.append(
        F.encounter_figure(
            s.states,
            pick,
            s.out / "encounters.png",
            count=o.encounters,
            unit=s.unit,
            title=f"Closest encounters of {s.label}",
        )
    )
    if s.states["id"].nunique() <= 5:
        title = f"All trajectories of {s.label}"
        if len(pick):
            title += f"\n(boxes at the closest approach, t = {pick['t_closest'].iloc[0]:g})"
        mark = pick["t_closest"].iloc[0] if len(pick) else None
        written.append(
            F.scenario_figure(s.states, s.out / "trajectories.png", title, unit=s.unit, mark=mark)
        )
    close = enc[enc["min_distance"] < float(s.states["length"].max())]
    written.append(
        F.sides_figure(
            passing_sides(close),
            s.out / "sides.png",
            time_unit=s.time_unit,
            t_range=s.states["time"].agg(["min", "max"]),
            title=f"Passing sides of close encounters, {s.label}",
        )
    )
    if o.animate:
        written.append(
            F.animate(
                s.states,
                s.out / "animation.gif",
                stride=o.stride,
                unit=s.unit,
                time_unit=s.time_unit,
            )
        )
    return written
