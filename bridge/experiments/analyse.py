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
from bridge.analysis.bodies import fcd_bodies
from bridge.analysis.encounters import passing_sides
from bridge.analysis.runs import STATE_COLUMNS, Analysis, analyse, metrics_table, read_run
from bridge.analysis.stream import PAIRS, SUMO_PAIRS_NOTE, analyse_fcd, fcd_rows
from bridge.core.errors import ConfigError
from bridge.experiments.options import AnalyseOptions
from bridge.experiments.presets import outcome
from bridge.model.metrics import TAU_WINDOW, fit_decay
from bridge.sim.recording import write_json
from bridge.sumo.files import read_sumocfg


@dataclass(frozen=True)
class Subject:
    """What is analysed.

    Attributes:
        states: the states table (:data:`bridge.analysis.runs.STATE_COLUMNS`): a run's,
            or for an FCD file the rows its figures draw.
        trace: a run's trace, None for an FCD file.
        loss: a run's mean loss ``[T, 4]``, None for an FCD file.
        out: the folder the outputs go to.
        unit, time_unit: the lengths' and times' units, for the figures.
        label: the path, for titles.
        summary: a run's ``summary.json`` (empty for an FCD file).
        car_length: the reference car (close encounters are closer than it).
        t_range: ``(first, last)`` time of the record.
    """

    states: pd.DataFrame
    trace: pd.DataFrame | None
    loss: np.ndarray | None
    out: Path
    unit: str
    time_unit: str
    label: str
    summary: dict
    car_length: float
    t_range: tuple[float, float]


def analyse_command(o: AnalyseOptions) -> int:
    """Print the metrics of a run folder or an FCD file and write its figures and tables."""
    if o.path.is_dir():
        s = read_run_subject(o)
        v_max = s.summary.get("config", {}).get("model", {}).get("v_max", 1.0)
        an = analyse(s.states, s.trace, v_max=v_max)
    elif o.path.is_file():
        s, an = analyse_fcd_file(o)
    else:
        raise ConfigError(f"no run folder or FCD file {o.path}")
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


def read_run_subject(o: AnalyseOptions) -> Subject:
    """A run folder as a :class:`Subject`."""
    run = read_run(o.path)
    states = run.states()
    if states.empty:
        raise ConfigError(f"{o.path} holds no vehicle positions")
    return Subject(
        states,
        run.trace,
        run.mean_loss,
        o.out or o.path / "analysis",
        "model units",
        "steps",
        str(o.path),
        run.summary,
        float(states["length"].max()),
        tuple(states["time"].agg(["min", "max"])),
    )


def fcd_of(o: AnalyseOptions) -> tuple[Path, Path | None]:
    """``(FCD file, sumocfg or None)``: the path and ``--sumocfg``, or for a ``.sumocfg``
    named as the path, the FCD its ``fcd-output`` writes."""
    cfg = o.sumocfg
    if not o.path.name.endswith(".sumocfg"):
        return o.path, Path(cfg) if cfg else None
    written = read_sumocfg(o.path).values.get("fcd-output")
    if not written:
        raise ConfigError(f"{o.path} writes no fcd-output: name the FCD file and --sumocfg CFG")
    return o.path.parent / written, o.path


def analyse_fcd_file(o: AnalyseOptions) -> tuple[Subject, Analysis]:
    """An FCD file, streamed (:func:`bridge.analysis.stream.analyse_fcd`), with its sizes
    (:func:`bridge.analysis.bodies.fcd_bodies`) and the rows its figures draw."""
    pairs = o.pairs
    if pairs not in PAIRS:
        raise ConfigError(f"--pairs {pairs}: expected one of {', '.join(PAIRS)}")
    path, cfg = fcd_of(o)
    if not path.is_file():
        raise ConfigError(f"no FCD file {path}")
    bodies = fcd_bodies(path, cfg, o.vtypes, o.car_length, o.car_width)
    fa = analyse_fcd(path, bodies, pairs, o.net)
    if not fa.ids:
        raise ConfigError(f"{o.path} holds no vehicle positions")
    if pairs == "all":
        print(SUMO_PAIRS_NOTE)
    elif not fa.metrics["learners"]:
        print(
            f"note: no learner in {path} (learner types: "
            f"{', '.join(sorted(bodies.learners or ())) or 'none known'}): collisions, "
            "encounters and the rule test count only pairs with a learner; --pairs all "
            "pairs SUMO's own bodies"
        )
    enc = fa.encounters
    ids = set(picked(enc, o.encounters)[["a", "b"]].to_numpy().ravel())
    small = len(fa.ids) <= 5

    def keep(st):
        k = st["id"].isin(ids).to_numpy() | small
        if o.animate:  # the analysed bodies at every stride-th frame
            k |= st["learner"].to_numpy() & (st["frame"].to_numpy() % o.stride == 0)
        return k

    states = fcd_rows(path, bodies, keep, o.net) if ids or small or o.animate else None
    if states is None or states.empty:
        states = pd.DataFrame(columns=list(STATE_COLUMNS)).astype({"id": str})
    out = o.out or path.parent / f"{path.name.split('.')[0]}-analysis"
    unit, label = bodies.unit, str(path)
    s = Subject(states, None, None, out, unit, "FCD time", label, {}, bodies.car_length, fa.t_range)
    return s, Analysis(states, pd.DataFrame(), fa.collisions, enc, None, fa.metrics)


def picked(enc: pd.DataFrame, count: int) -> pd.DataFrame:
    """The encounters the figure draws: the closest complete ones (else the closest)."""
    pick = enc[enc["complete"]].sort_values("min_distance")
    return (pick if len(pick) else enc.sort_values("min_distance")).head(count)


def metrics(s: Subject, an: Analysis) -> dict:
    """The analysis' metrics, with the contacts with SUMO's traffic a SUMO run counted,
    and the loss fit of a run."""
    m = dict(an.metrics)
    if s.summary.get("backend") == "sumo":
        # learner-SUMO contacts by kind, as the run counted them every step (the trace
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
    pick = picked(enc, len(enc))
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
    if 0 < s.states["id"].nunique() <= 5:
        title = f"All trajectories of {s.label}"
        if len(pick):
            title += f"\n(boxes at the closest approach, t = {pick['t_closest'].iloc[0]:g})"
        mark = pick["t_closest"].iloc[0] if len(pick) else None
        written.append(
            F.scenario_figure(s.states, s.out / "trajectories.png", title, unit=s.unit, mark=mark)
        )
    close = enc[enc["min_distance"] < s.car_length]
    written.append(
        F.sides_figure(
            passing_sides(close),
            s.out / "sides.png",
            time_unit=s.time_unit,
            t_range=s.t_range,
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
