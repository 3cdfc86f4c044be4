"""Every command line the SUMO backend starts SUMO with: the run's (libsumo or, for
``--gui``, ``sumo-gui`` through TraCI) and the throwaway simulation that empties libsumo's
process-wide state (:class:`bridge.sumo.backend.SumoBackend`).

Functions of the resolved run, and what is said when SUMO starts: its own messages held
while it starts (:func:`holding_stderr`, :func:`refusal`: a refused start is one line) and
the options under which it cannot host the learners (:func:`check_hostable`). Nothing here
imports libsumo or traci.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import shutil
import socket
import sys
import tempfile
from pathlib import Path

from bridge.core.errors import ConfigError
from bridge.sumo import depot
from bridge.sumo.files import scale_value
from bridge.sumo.scenario import SumoRun

#: --gui: sumo-gui starts playing at once, closes with the run, in a window of this size
#: (each unless the pass-through options set it themselves)
GUI_ARGS = (("--start",), ("--quit-on-end",), ("--window-size", "1000,1000"))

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


#: SUMO's options the bridge reads from the sumocfg or sets itself, and what to do
#: instead: after ``--`` SUMO would run another configuration than the bridge resolved
#: (another clock, units, seed or files than the learners', silently)
OWN_OPTIONS = {
    "configuration-file": "give the sumocfg as the command's argument",
    "net-file": "name it in the sumocfg",
    "route-files": "name them in the sumocfg",
    "additional-files": "name them in the sumocfg",
    "begin": "set it in the sumocfg",
    "step-length": "set it in the sumocfg",
    "route-steps": "set it in the sumocfg",
    "end": "use --steps, or the sumocfg's <end>",
    "seed": "use --seed",
    "random": "use --seed",
}
#: SUMO's one-letter names of those options
OWN_SHORT = {
    "c": "configuration-file",
    "n": "net-file",
    "r": "route-files",
    "a": "additional-files",
    "b": "begin",
    "e": "end",
    "s": "route-steps",
}


def check_passthrough(extra) -> None:
    """Refuse pass-through options (after ``--``) that the bridge takes from the sumocfg
    or sets itself (:data:`OWN_OPTIONS`), long (``--name value``, ``--name=value``) or
    short (``-b``).

    Raises:
        ConfigError: one line naming the option and what to do instead; a ``--scale``
            that is no number (:func:`demand_scale`).
    """
    demand_scale(extra)
    for arg in extra:
        if arg.startswith("--"):
            name = arg[2:].split("=", 1)[0]
        elif len(arg) == 2 and arg[0] == "-":
            name = OWN_SHORT.get(arg[1], "")
        else:
            continue
        if name in OWN_OPTIONS:
            raise ConfigError(
                f"SUMO option {arg} after --: the bridge reads {name} from the sumocfg, and "
                f"SUMO would run another configuration than the learners'; {OWN_OPTIONS[name]}"
            )


#: SUMO options, as ``simulation.getOption`` reads them, under which SUMO cannot host the
#: learners, and why (bridge/sumo/SUMO.md)
UNHOSTABLE = {
    "mesosim": (
        "the mesoscopic model ignores moveToXY and has no context subscriptions, so the "
        "learners would stay on the depot and sense none of SUMO's bodies; run the "
        "scenario without --mesosim"
    ),
}


@contextlib.contextmanager
def holding_stderr():
    """Hold the process's stderr (file descriptor 2, where SUMO writes its messages) in a
    file for the block; yields the list that then holds its lines. If the block returns,
    they are written out to stderr as they were; if it raises, they are the caller's to
    say (:func:`refusal`), so that a refused start is one line."""
    said: list[str] = []
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as held:
        os.dup2(held.fileno(), 2)
        failed = True
        try:
            yield said
            failed = False
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            held.seek(0)
            text = held.read()
            if failed:
                said.extend(text.decode(errors="replace").splitlines())
            elif text:
                os.write(2, text)


def refusal(config_file, said: list[str], error: BaseException) -> str:
    """One line of why SUMO refused to start ``config_file``: its ``Error:`` messages
    (their indented continuation lines joined on), then the exception's own text."""
    parts, inside = [], False
    for line in said:
        inside = line.startswith("Error:") or (inside and line[:1].isspace())
        if inside and line.strip():
            parts.append(line.strip().removeprefix("Error:").strip())
    return f"SUMO refused {config_file}: " + " ".join(dict.fromkeys([*parts, str(error).strip()]))


def check_hostable(get_option) -> None:
    """Refuse a SUMO that started with an option under which it cannot host the learners
    (:data:`UNHOSTABLE`), however it was set (in the sumocfg or after ``--``).

    Args:
        get_option: SUMO's ``simulation.getOption`` (name -> value as text).

    Raises:
        ConfigError: one line naming the option and why.
    """
    for name, why in UNHOSTABLE.items():
        if get_option(name).strip().lower() in ("true", "1"):
            raise ConfigError(f"SUMO runs with {name} on: {why}")


def demand_scale(extra, configured: float = 1.0) -> float:
    """The ``--scale`` SUMO runs with: the last one of the pass-through options ``extra``,
    else the sumocfg's (``configured``). SUMO scales every vehicle of the route files by
    it, the learners too.

    Raises:
        ConfigError: a ``--scale`` that is not a number >= 0.
    """
    scale, args = configured, [*extra, ""]
    for k, arg in enumerate(args[:-1]):
        if arg == "--scale" or arg.startswith("--scale="):
            text = arg.split("=", 1)[1] if "=" in arg else args[k + 1]
            scale = scale_value(text, "SUMO option --scale after --")
    return scale


def start_args(run: SumoRun, extra: list[str], inputs: Path = Path(".")) -> list[str]:
    """SUMO's command line for a run.

    SUMO writes no FCD of its own: the bridge writes the run's ``fcd.parquet`` from what
    it reads (:mod:`bridge.sumo.frames`); the pass-through options may still ask SUMO for
    the whole city's (``--fcd-output FILE``).

    Args:
        run: the resolved scenario.
        extra: pass-through options (after ``--`` on the bridge's command line).
        inputs: the folder for the hidden depot's files (:mod:`bridge.sumo.depot`); it must
            live as long as SUMO runs.
    """
    scn = run.scenario
    # --random false: the seed holds even where the sumocfg asks SUMO for <random>
    args = ["sumo", "-c", str(scn.config_file), "--seed", str(run.config.seed), "--random", "false"]
    args += depot.sumo_options(scn, inputs)
    return args + list(extra)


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
