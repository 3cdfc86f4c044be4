"""Every command line the SUMO backend starts SUMO with: the run's (libsumo or, for
``--gui``, ``sumo-gui`` through TraCI) and the throwaway simulation that empties libsumo's
process-wide state (:class:`bridge.sumo.backend.SumoBackend`).

Pure functions of the resolved run (the FCD's edge filter read from its net, written
beside the depot's files); nothing here imports libsumo or traci.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import socket
from pathlib import Path

import numpy as np

from bridge.core.errors import ConfigError
from bridge.sumo import depot
from bridge.sumo.files import parse_xml
from bridge.sumo.scenario import SumoRun
from bridge.sumo.sensing import circle

#: --gui: sumo-gui starts playing at once, closes with the run, in a window of this size
#: (each unless the pass-through options set it themselves)
GUI_ARGS = (("--start",), ("--quit-on-end",), ("--window-size", "1000,1000"))

FCD_FILTER = "--fcd-output.filter-edges.input-file"
#: the bridge's FCD edge filter reaches this much farther than its radius (m): a learner's
#: own drift beyond the polygon, lanes' and sidewalks' widths
FCD_MARGIN_M = 50.0

#: a one-edge net with no vehicles for the throwaway simulation (netconvert output)
EMPTY_NET = """<?xml version="1.0" encoding="UTF-8"?>
<net version="1.20" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance">
    <location netOffset="0.00,0.00" convBoundary="0.00,0.00,10.00,0.00"
              origBoundary="0.00,0.00,10.00,0.00" projParameter="!"/>
    <edge id="e" from="a" to="b" priority="-1">
        <lane id="e_0" index="0" speed="13.89" length="10.00" shape="0.00,-1.60 10.00,-1.60"/>
    </edge>
    <junction id="a" type="dead_end" x="0.00" y="0.00" incLanes="" intLanes=""
              shape="0.00,0.00 0.00,-3.20"/>
    <junction id="b" type="dead_end" x="10.00" y="0.00" incLanes="e_0" intLanes=""
              shape="10.00,-3.20 10.00,0.00"/>
</net>
"""


def start_args(
    run: SumoRun,
    out: Path | None,
    trace_every: int,
    extra: list[str],
    fcd_begin: float | None = None,
    inputs: Path = Path("."),
) -> list[str]:
    """SUMO's command line for a run.

    Args:
        run: the resolved scenario.
        out: output folder for SUMO's own FCD (``fcd.parquet``), or None for none.
        trace_every: FCD period in steps (``--trace-every``).
        extra: pass-through options (after ``--`` on the bridge's command line).
        fcd_begin: first FCD time (s) when resuming (the earlier frames exist already).
        inputs: the folder for the hidden depot's files (:mod:`bridge.sumo.depot`); it must
            live as long as SUMO runs.
    """
    scn = run.scenario
    args = ["sumo", "-c", str(scn.config_file), "--seed", str(run.config.seed)]
    args += depot.sumo_options(scn, inputs)
    if out is not None:
        args += ["--fcd-output", str((out / "fcd.parquet").resolve())]
        radius = run.config.output.fcd_radius
        args += fcd_scope(radius)
        if radius is not None and FCD_FILTER not in extra:
            args += [FCD_FILTER, str(fcd_edges(scn, radius, Path(inputs)))]
        if trace_every > 1:
            args += ["--device.fcd.period", repr(trace_every * scn.step_length)]
        # the first frame is the learners' departure onto the depot, before the run's
        # step 0 (their spawns); a resumed run's first is the checkpoint's next
        first = scn.begin + scn.step_length if fcd_begin is None else fcd_begin
        args += ["--device.fcd.begin", repr(first)]
    return args + list(extra)


def fcd_scope(radius: float | None) -> list[str]:
    """SUMO's options for the bodies the FCD holds (:attr:`OutputConfig.fcd_radius`).

    Only the learners carry an FCD device (``has.fcd.device`` on their vType:
    :mod:`bridge.sumo.depot`); SUMO writes every body within ``radius`` metres of one as
    well, without a device of its own, so SUMO's vehicles keep the tripinfo (its
    ``devices``) of a plain run. None: every vehicle and person carries one, as SUMO's
    own ``--fcd-output`` gives them.
    """
    if radius is None:
        return []
    return [
        "--device.fcd.probability", "0",
        "--person-device.fcd.probability", "0",
        "--device.fcd.radius", repr(float(radius)),
    ]  # fmt: skip


def fcd_edges(scenario, radius_m: float, folder: Path) -> Path:
    """SUMO's FCD edge filter for the bridge's FCD (``--fcd-output.filter-edges.input-file``):
    the depot's edge and every edge (internal ones too: crossings, walking areas) with a
    lane within the driving polygon's circumradius + ``radius_m`` + :data:`FCD_MARGIN_M`
    of its centre (:func:`bridge.sumo.sensing.circle`), one id a line, written into
    ``folder``.

    Why: SUMO's FCD output visits every edge's persons, sorted, every step, whatever the
    radius (bridge/sumo/SUMO.md); with the filter it visits only these. The FCD stays the
    same: every body it writes (a learner, or a body within ``radius_m`` of one) is on an
    edge that passes within that distance (SUMO keys a body by its route's edge, whose
    lanes reach where the body is; an off-road learner's is the depot's).
    """
    x, y, r = circle(scenario.polygon_m)
    reach = r + radius_m + FCD_MARGIN_M
    ids, starts, ends = [], [], []
    for edge in parse_xml(scenario.net_file, "net-file").iter("edge"):
        for lane in edge.iter("lane"):
            # (x, y) of each point; a net with elevation writes x,y,z
            xy = [p.split(",")[:2] for p in lane.get("shape", "").split()]
            pts = np.array(xy + xy[-1:], dtype=np.float64).reshape(-1, 2)  # >= 1 segment
            if len(pts) > 1:
                ids += [edge.get("id")] * (len(pts) - 1)
                starts.append(pts[:-1])
                ends.append(pts[1:])
    keep = {depot.EDGE_ID}
    if ids:
        a, b = np.concatenate(starts), np.concatenate(ends)
        ab, ap = b - a, np.array([x, y]) - a
        t = np.clip((ap * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-300), 0.0, 1.0)
        gap = ap - t[:, None] * ab
        near = np.flatnonzero((gap * gap).sum(1) <= reach * reach)
        keep.update(ids[k] for k in near.tolist())
    path = Path(folder) / "bridge.fcd-edges.txt"
    path.write_text("".join(f"{i}\n" for i in sorted(keep)))
    return path


def gui_args(args: list[str], extra: list[str]) -> list[str]:
    """``sumo-gui``'s command line for the run's ``args`` (:func:`start_args`): the
    binary, then :data:`GUI_ARGS` the pass-through options ``extra`` leave unset."""
    own = [a for opt in GUI_ARGS if opt[0] not in extra for a in opt]
    return [gui_binary()] + own + args[1:]


def binary(name: str) -> str:
    """A SUMO executable (``sumo``, ``sumo-gui``, ``netconvert``, ...): the eclipse-sumo
    wheel's, else the one on PATH.

    Raises:
        ConfigError: neither is there.
    """
    wheel = importlib.util.find_spec("sumo")  # the eclipse-sumo wheel, found, not imported
    if wheel is not None and wheel.origin:
        path = os.path.join(os.path.dirname(wheel.origin), "bin", name)
        if os.access(path, os.X_OK):
            return path
    path = shutil.which(name)
    if path is None:
        raise ConfigError(f"{name} not found (pip install eclipse-sumo, or put it on PATH)")
    return path


def gui_binary() -> str:
    """The sumo-gui executable (:func:`binary`; ConfigError naming --gui if missing)."""
    try:
        return binary("sumo-gui")
    except ConfigError:
        raise ConfigError(
            "--gui needs sumo-gui (pip install eclipse-sumo, or put it on PATH)"
        ) from None


def free_port() -> int:
    """A local TCP port free now: traci.start is given a fixed port so that it tries once
    (left to choose, it relaunches a failing sumo-gui up to 60 times)."""
    with socket.socket() as sock:
        sock.bind(("localhost", 0))
        return sock.getsockname()[1]


def empty_args(folder: Path) -> list[str]:
    """The throwaway simulation's command line; its net is written into ``folder``.

    ``--no-warnings``: it would warn once per stale id ("was removed though being
    controlled").
    """
    net = Path(folder) / "empty.net.xml"
    net.write_text(EMPTY_NET)
    return ["sumo", "-n", str(net), "--no-warnings", "--no-step-log"]
