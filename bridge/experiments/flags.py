"""The flag vocabulary of the command line, shared by :mod:`bridge.cli` and the sweeps.

Every command's flags, their types and help, and :data:`COMMANDS`, one table of the
commands: :mod:`bridge.cli` builds its parser from it and dispatches; a sweep
(:mod:`bridge.experiments.spec`) reads a command's keys off the same definitions
(:func:`command_parser`) and turns a trial into the command's options through the same
conversion (:func:`parse_command`), so a flag added here is a sweep key at once. The
parser records which options the user wrote (:class:`Parser`); the options themselves are
frozen dataclasses (:mod:`bridge.experiments.options`), built once from the parsed line.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import cache

from bridge.core import variants
from bridge.core.config import ModelConfig, OutputConfig, WorldConfig
from bridge.core.errors import ConfigError
from bridge.experiments import catalogue
from bridge.experiments import options as O
from bridge.policies import registry
from bridge.sim.layout import ON_ARRIVAL
from bridge.sim.presets import BENCHMARKS, PRESETS

EXIT_USAGE = 2
EXIT_FAILED = 1
EXIT_INTERRUPTED = 130

# The compiled kernel's parallel step (above 40 000 pairs: N > 200) runs on numba's OpenMP
# layer, libgomp, which reads its wait policy once, when it loads. By default a worker
# keeps spinning after each parallel region, competing for the core with the loop's
# single-threaded work that follows (SUMO's step, write-back, bookkeeping); waiting
# passively leaves that core to it (bench.md). It changes no result (the parallel step is
# bit-identical to the serial one); a policy set in the environment stands.
OMP_WAIT_POLICY = "PASSIVE"

#: the namespace attribute holding the dests the user wrote
GIVEN = "given"


class HelpFormatter(argparse.HelpFormatter):
    """Each option's default at the end of its help, once, where it has one to show.

    Not for an option whose help already says its default, a switch, or an option whose
    default is None or empty (its help says in words what happens without it).
    """

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        d = action.default
        if (
            "default" in text
            or not action.option_strings
            or action.nargs == 0
            or d is None
            or d is argparse.SUPPRESS
            or d == []
        ):
            return text
        return text + " (default: %(default)s)"


def _recording(action: type[argparse.Action]) -> type[argparse.Action]:
    """``action`` that also adds its dest to the namespace's :data:`GIVEN` set when the
    user writes the option (argparse fills in defaults without calling actions)."""

    class Recorded(action):
        def __call__(self, parser, namespace, values, option_string=None):
            super().__call__(parser, namespace, values, option_string)
            if option_string is not None:
                namespace.__dict__.setdefault(GIVEN, set()).add(self.dest)

    Recorded.__name__ = action.__name__
    return Recorded


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage dump), no abbreviated options, defaults in
    every ``--help``, and a record of the options the user wrote (:data:`GIVEN`).

    Args:
        raises: raise a ConfigError instead of printing the error and exiting (a sweep
            validating a trial).
    """

    #: dest that collects everything after a ``--`` (``bridge run CFG ... -- SUMO options``);
    #: argparse alone cannot, once a positional before the options was consumed.
    passthrough: str | None = None

    def __init__(self, *args, raises: bool = False, **kwargs) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)
        self.raises = raises
        for name in (None, "store", "store_true", "append"):
            self.register("action", name, _recording(self._registry_get("action", name)))

    def error(self, message: str):
        if self.raises:
            raise ConfigError(message)
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(EXIT_USAGE)

    def parse_known_args(self, args=None, namespace=None):
        if self.passthrough is not None and args is not None and "--" in args:
            args = list(args)
            cut = args.index("--")
            namespace, extras = super().parse_known_args(args[:cut], namespace)
            setattr(namespace, self.passthrough, args[cut + 1 :])
            return namespace, extras
        return super().parse_known_args(args, namespace)


def int_at_least(minimum: int, expected: str):
    """An argparse ``type``: an integer >= ``minimum``, else one line saying ``expected``."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            v = None
        if v is None or v < minimum:
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
        return v

    return parse


positive_int = int_at_least(1, "a positive integer")
nonneg_int = int_at_least(0, "an integer >= 0")


# -- flag groups shared by several commands ----------------------------------------------


#: the model's flags, one per ModelConfig field: (field, argparse options, help)
MODEL_FLAGS = (
    ("lambda1", {"type": float}, "phi1 weight"),
    ("lambda2", {"type": float}, "phi2 weight"),
    ("eta", {"type": float}, "learning rate"),
    ("eps", {"type": float}, "time step"),
    ("recurrence", {}, "elman, sync or settle-K. Parameters of the 754 that a one-step "
     "gradient can train: elman 754, sync 58 (output rows only), settle-1 10, settle-2 at "
     "most 178 (never W_hh), settle-K with K >= 3 754 (summary.json: trainable_parameters)"),
    ("order", {"type": int, "choices": (0, 1)}, "estimate order of the others in the loss"),
    ("inputs", {"choices": ("raw", "log1p")}, "stabiliser: log1p feeds sign(phi) "
     "log(1+|phi|) of phi1, phi2 to the network"),
    ("grad_clip", {"type": float}, "stabiliser: per-particle gradient 2-norm cap (off by "
     "default)"),
    ("speed_floor", {"type": float}, "study option: slowest speed as a share of v_max, in "
     "[0, 0.5] (0.5: the paper, cars never slow below half speed; 0: they can stop)"),
    ("extent", {"type": float}, "study option: size-aware distance, pair terms use the gap "
     "|dr| - extent (0: the paper's centre distances)"),
    ("grad_steps", {"type": positive_int}, "study option: gradient steps per time step (1: "
     "the paper)"),
    ("dtype", {"choices": ("float64", "float32")}, "floating-point type of the model's "
     "arithmetic"),
    ("device", {}, "torch device"),
    ("kernel", {"choices": ("auto", "numba", "torch")}, "auto: compiled numba kernel on the "
     "CPU, torch (autograd reference) elsewhere"),
    ("cutoff", {"type": float}, "neighbour cut-off radius (opt-in approximation; by default "
     "exact all-pairs)"),
)  # fmt: skip


def add_model_flags(p: argparse.ArgumentParser, defaults: ModelConfig) -> None:
    """The learning model's options (bridge/model/MODEL.md), one flag per ModelConfig field
    (:data:`MODEL_FLAGS`)."""
    g = p.add_argument_group("model (bridge/model/MODEL.md)")
    for name, options, text in MODEL_FLAGS:
        g.add_argument(O.flag(name), default=getattr(defaults, name), help=text, **options)


def add_policy_flags(p: argparse.ArgumentParser) -> None:
    """What drives the cars: ``--policy``, ``--variant``, ``--set``, ``--evaluate``."""
    g = p.add_argument_group("policy (what drives the cars)")
    g.add_argument(
        "--policy",
        default="learned",
        metavar="NAME",
        help="what drives the cars (default: learned), one of: " + registry.help_text(),
    )
    g.add_argument(
        "--variant",
        default=None,
        metavar="NAME",
        help="a named set of model options: " + variants.help_text(),
    )
    add_set_flag(
        g,
        "a setting, the same as its flag: a model key (lambda1=3e7, grad_clip=1, ...), "
        "arrival_radius, spawn_clearance, route_hold, policy, variant, or a policy parameter "
        "(orca.time_horizon=50; keys and defaults above)",
    )
    g.add_argument(
        "--evaluate",
        action="store_true",
        help="also report near misses (TTC < 50 steps), trip-time and path-length "
        "ratios to free flow and deadlock (bridge.sim.evaluation), in the summary "
        "table and summary.json",
    )


def add_output_flags(p: argparse.ArgumentParser, scenario: bool = False) -> None:
    """The run and its outputs: steps, seed, folder, checkpoints, trace, quiet.

    Args:
        scenario: a SUMO scenario's run, whose sumocfg gives the steps and the seed.
    """
    g = p.add_argument_group("run and outputs")
    if scenario:
        g.add_argument(
            "--steps",
            type=nonneg_int,
            default=None,
            help="SUMO steps after its two first (by default SUMO ends at the sumocfg's "
            "<end>: (end - begin) / step-length - 2 steps; else 10000)",
        )
        g.add_argument(
            "--seed", type=nonneg_int, default=None, help="random seed (the sumocfg's by default)"
        )
    else:
        g.add_argument("--steps", type=nonneg_int, default=10000, help="total steps of the run")
        g.add_argument("--seed", type=nonneg_int, default=0, help="random seed")
    g.add_argument("--out", default=None, help="output folder (default: runs/<timestamp>)")
    g.add_argument(
        "--checkpoint-every",
        type=nonneg_int,
        default=0,
        help="write checkpoint-<step>.npz every K steps (always at the end)",
    )
    g.add_argument(
        "--keep-checkpoints",
        type=nonneg_int,
        default=OutputConfig.keep_checkpoints,
        metavar="K",
        help="keep the K newest checkpoints, remove older ones once a newer one "
        "is written (0: keep all; default %(default)s)",
    )
    g.add_argument("--resume", default=None, metavar="CHECKPOINT", help="continue from it")
    g.add_argument(
        "--trace-every", type=positive_int, default=1, help="keep every K-th step in the trace"
    )
    g.add_argument("--quiet", action="store_true", help="no progress bar, no summary table")
    g.add_argument(
        "--on-diverge",
        choices=("stop", "restore"),
        default=OutputConfig.on_diverge,
        help="a particle whose network overflows: stop the run (default), or restore its "
        "initial network (W, b it was admitted with, h = 0) and go on, each restore said "
        "on stderr and listed in summary.json (restores: id, step, field, count)",
    )


def add_engine_flags(p: argparse.ArgumentParser, timeout_note: str = "") -> None:
    """``--address``, ``--cpus``, ``--timeout``: where and how the engine runs trials (the
    flags of ``bridge sweep`` and ``bridge compare``)."""
    p.add_argument(
        "--address",
        default=None,
        help="join a Ray cluster (auto, ray://host:10001); without it, a local Ray",
    )
    p.add_argument(
        "--cpus",
        type=int,
        default=None,
        help="size of the local Ray (by default this machine's CPUs), or the most "
        "CPUs used on a cluster",
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=None,
        metavar="S",
        help="per-trial timeout in seconds, a trial past it is a timeout row" + timeout_note,
    )


# -- each command's flags ----------------------------------------------------------------


def kinematic_arguments(k: argparse.ArgumentParser) -> None:
    w = WorldConfig()
    g = k.add_argument_group("world")
    g.add_argument("--n", type=int, default=w.n, help="number of particles")
    g.add_argument("--size", type=float, default=w.size, help="side of the square polygon")
    g.add_argument(
        "--car-length", type=float, default=w.car_length, help="car length (model units)"
    )
    g.add_argument("--car-width", type=float, default=w.car_width, help="car width (model units)")
    g.add_argument(
        "--arrival-radius",
        type=float,
        default=w.arrival_radius,
        help="a move that ends this close to the destination arrives",
    )
    g.add_argument(
        "--spawn-clearance",
        type=float,
        default=None,
        metavar="D",
        help="no two spawns closer than D (by default the car length, as the model pins it; "
        "cars may then start overlapping at a corner: a clearance over the car's diagonal, "
        "295.3, prevents it)",
    )
    add_model_flags(k, ModelConfig())
    add_output_flags(k)
    add_policy_flags(k)
    presets = ", ".join(PRESETS)
    k.add_argument(
        "--preset",
        default=None,
        choices=(*PRESETS, *BENCHMARKS),
        metavar="NAME",
        help=f"deterministic encounter set-up of Fig. 1 instead of the random spawn: {presets}; "
        f"benchmarks {', '.join(BENCHMARKS)} (sets --n and --size; try --steps 2500)",
    )
    k.add_argument(
        "--scenario",
        default=None,
        metavar="CFG",
        help="run a SUMO scenario's learners and driving polygon here, without SUMO traffic: "
        "model, world, layouts (bridge.start/heading/goals/on_arrival per vehicle or flow), "
        "steps and seed from its files as in bridge run; --set KEY=VALUE overrides bridge.* "
        "params; learners enter at their depart steps and flows' vehicles at theirs, and "
        "leave after bridge.stay, as SUMO departs them",
    )
    k.add_argument(
        "--on-arrival",
        default=None,
        choices=ON_ARRIVAL,
        help="with --preset: what every car does at its last goal (by default the preset's "
        "own; bridge compare runs the encounter presets with leave)",
    )


def run_arguments(r: argparse.ArgumentParser) -> None:
    r.add_argument("config", metavar="CFG", help="the scenario's .sumocfg")
    add_set_flag(
        r,
        "override a bridge.* parameter (model units), e.g. --set lambda1=3e7; "
        "--set policy=NAME drives every learning vType by that policy; policy parameters "
        "as in bridge kinematic --help (--set orca.time_horizon=50)",
    )
    r.add_argument(
        "--evaluate",
        action="store_true",
        help="also report near misses, trip-time and path-length ratios and "
        "deadlock (bridge.sim.evaluation), in the summary table and summary.json",
    )
    r.add_argument(
        "--gui",
        action="store_true",
        help="watch it live: the same run through TraCI in sumo-gui (needs a display), "
        "each learner's destination drawn as a disk in its colour",
    )
    r.add_argument(
        "--fcd-radius",
        type=O.fcd_radius,
        default=OutputConfig.fcd_radius,
        metavar="M|all",
        help="fcd.parquet (written by the bridge, SUMO's values and tabular layout) holds "
        f"the learners and every body they sensed within M metres of one (default "
        f"{OutputConfig.fcd_radius:g}); all: every body they sensed. The whole city's FCD: "
        "SUMO's own, -- --fcd-output FILE",
    )
    add_output_flags(r, scenario=True)
    r.set_defaults(sumo_args=[])


def sweep_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", nargs="?", metavar="SPEC.toml", help="the sweep specification")
    p.add_argument("--out", default=None, help="sweep folder (default: runs/sweep-<spec>)")
    add_engine_flags(p, timeout_note=" (overrides the spec's timeout_s)")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no table")
    p.add_argument(
        "--bench",
        action="store_true",
        help="the speed case: paper-world trials back to back against the sweep (no SPEC)",
    )
    p.add_argument(
        "--bench-rounds",
        type=int,
        default=3,
        help="--bench: rounds, alternating the order of the variants",
    )
    p.add_argument("--bench-trials", type=int, default=40, help="--bench: trials per variant")
    p.add_argument("--bench-steps", type=int, default=3000, help="--bench: steps per trial")


def add_set_flag(p, what: str) -> None:
    """A command's ``--set KEY=VALUE`` items (:mod:`bridge.sim.settings`), into ``overrides``."""
    kw = {"dest": "overrides", "action": "append", "default": [], "metavar": "KEY=VALUE"}
    p.add_argument("--set", help=what + "; repeatable", **kw)


def compare_arguments(c: argparse.ArgumentParser) -> None:
    c.add_argument("--policies", default=catalogue.COMPARE_POLICIES, help="comma-separated")
    c.add_argument(
        "--scenarios",
        default=catalogue.COMPARE_SCENARIOS,
        help="comma-separated names, or paths to your own .sumocfg (a bridge run each)",
    )
    c.add_argument("--seeds", type=positive_int, default=5, help="seeds 0 .. N-1")
    steps = "total steps of every run (by default each scenario's own length)"
    c.add_argument("--steps", type=positive_int, default=None, help=steps)
    c.add_argument(
        "--out",
        default=None,
        help="comparison folder (default: runs/compare-<time>); rerunning into "
        "the same folder runs only the trials not finished there",
    )
    add_set_flag(
        c,
        "a setting of every run, in bridge run's grammar (lambda1=3e7, route_hold=260), "
        "not one the grid sets (policy, variant, preset, steps, seed)",
    )
    add_engine_flags(c)
    c.add_argument("--quiet", action="store_true", help="no progress bar, no table")


def bench_arguments(b: argparse.ArgumentParser) -> None:
    b.add_argument("--n", default="50,1000,10000,100000", help="comma-separated particle counts")
    b.add_argument("--quick", action="store_true", help="fewer repeats")
    b.add_argument("--json", default=None, metavar="FILE", help="also write the results here")
    b.add_argument(
        "--city",
        nargs="?",
        const="cpu",
        choices=("cpu", "instructions"),
        help="bridge vs libsumo on a city (bench_city): CPU seconds, or instructions (valgrind)",
    )
    b.add_argument("--city-files", metavar="WITH.sumocfg,PLAIN.sumocfg", help="--city on yours")
    b.add_argument("--city-steps", type=positive_int, help="SUMO steps a --city run (600)")
    b.add_argument(
        "--fcd-rows",
        metavar="K[,K]",
        help="also (only, without --n) time `bridge analyse` on a synthetic city FCD of K rows "
        "(2000 bodies: 20 learners, cars, pedestrians; Parquet): wall time and peak memory",
    )


def analyse_arguments(an: argparse.ArgumentParser) -> None:
    an.add_argument(
        "path",
        metavar="RUN_DIR_OR_FCD",
        help="run folder, FCD .xml/.csv/.parquet, or a .sumocfg (the FCD its fcd-output writes)",
    )
    an.add_argument(
        "--out",
        default=None,
        help="figure folder (default: <run>/analysis for a run folder, <name>-analysis "
        "beside an FCD file <name>.<ext>)",
    )
    an.add_argument("--encounters", type=positive_int, default=4, help="encounters to draw")
    an.add_argument("--animate", action="store_true", help="also write animation.gif")
    an.add_argument("--stride", type=positive_int, default=10, help="animation frame stride")
    an.add_argument(
        "--pairs",
        choices=("learners", "all"),
        default="learners",
        help="pairs in collisions, encounters and the rule test: those with a learner in them "
        "(default), or all: SUMO's own bodies among themselves too (SUMO lets vehicles on "
        "overlapping junction lanes and pedestrians sharing a sidewalk stripe overlap: not "
        "collisions in SUMO's sense)",
    )
    g = an.add_argument_group(
        "geometry of an FCD file",
        "an FCD file is analysed in metres with each type's vType length and width, from the "
        "scenario of the run folder it sits in, --sumocfg, --vtypes and SUMO's built-in types "
        "(a type none defines is an error); --car-length and --car-width give every body one "
        "size instead (the FCD's units)",
    )
    g.add_argument(
        "--sumocfg",
        default=None,
        metavar="CFG",
        help="the scenario whose route and additional files hold the FCD's vTypes",
    )
    g.add_argument(
        "--vtypes",
        default=None,
        metavar="FILES",
        help="comma-separated SUMO route/additional files with the <vType>s",
    )
    g.add_argument(
        "--net",
        default=None,
        metavar="NET",
        help="the .net.xml whose projection converts geo FCD (lon, lat) to metres",
    )
    g.add_argument(
        "--car-length",
        type=float,
        default=None,
        help="every body's length in the FCD's units (with --car-width)",
    )
    g.add_argument(
        "--car-width",
        type=float,
        default=None,
        help="every body's width in the FCD's units (with --car-length)",
    )


def reproduce_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seeds", type=int, default=5, help="seeds 0..K-1 per variant")
    p.add_argument("--steps", type=int, default=10000, help="steps per run")
    p.add_argument("--n", type=int, default=50, help="particles per run")
    p.add_argument(
        "--variants",
        default=None,
        help="comma-separated subset (by default all: "
        f"{','.join(catalogue.ONE_AT_A_TIME)}; with --full-grid, its 13)",
    )
    p.add_argument(
        "--full-grid",
        action="store_true",
        help="recurrence x lambda x order (12) + stabilised instead of one at a time",
    )
    p.add_argument(
        "--jobs",
        type=int,
        default=os.cpu_count() or 1,
        help="CPUs of the local Ray (parallel runs; by default this machine's), or the most "
        "used on a cluster",
    )
    p.add_argument(
        "--address",
        default=None,
        help="join a Ray cluster (auto, ray://host:10001); without it, a local Ray",
    )
    p.add_argument("--out", default=None, help="output folder (default: runs/reproduce-<time>)")
    p.add_argument("--quiet", action="store_true", help="no line per finished run")
    p.add_argument(
        "--docs",
        action="store_true",
        help="instead: run the commands behind every generated table of README.md and "
        "scenarios/README.md and write the tables back, stamped (runs in --out, default "
        "runs/docs; finished runs reused)",
    )
    p.add_argument("--only", default=None, help="with --docs: comma-separated block names")


# -- the commands ------------------------------------------------------------------------


@dataclass(frozen=True)
class Command:
    """One subcommand of ``bridge``.

    Attributes:
        name: what follows ``bridge``.
        help: one line in ``bridge --help``.
        description: the top of ``bridge NAME --help``.
        arguments: adds the command's flags to its parser.
        options: ``(values, given) -> the command's options`` (:mod:`.options`).
        check: ``(values, given) -> None``: the combinations the command refuses, checked
            before ``options`` (a sweep checks each key alone without them, then all).
        passthrough: the dest that takes everything after ``--``.
    """

    name: str
    help: str
    description: str
    arguments: Callable[[argparse.ArgumentParser], None]
    options: Callable[[Mapping, frozenset], object]
    check: Callable[[Mapping, frozenset], None] | None = None
    passthrough: str | None = None


def _commands() -> dict[str, Command]:
    compare_help = (
        "Run every policy on every scenario for every seed (the same spawns and "
        "destinations under every policy) and write table.md (mean +- sd over seeds), "
        "results.parquet (one row per run) and compare.png. Every run is a bridge kinematic "
        "run (a bridge run for a .sumocfg scenario) in a Ray worker (the bridge sweep "
        "engine), with its folder under --out; "
        "rerunning into the same --out runs only the trials not finished there. Policies: "
        f"{registry.help_text()}. Variants of the learned model: {variants.help_text()}. "
        f"Scenarios: {', '.join(catalogue.compare_scenarios())}, or a path to a .sumocfg."
    )
    table = (
        Command(
            "kinematic",
            "the standalone kinematic world (the paper's model as pinned in bridge/model/MODEL.md)",
            "Run the standalone world of bridge/model/MODEL.md and write trace, FCD, summary. "
            "It implements the paper's model as that file pins it; it does not reproduce all "
            "of the paper's results (see the README's findings).",
            kinematic_arguments,
            O.kinematic_options,
            O.check_kinematic,
        ),
        Command(
            "run",
            "co-simulate with SUMO: python -m bridge run scenarios/polygon.sumocfg",
            "Run a SUMO scenario whose learning vehicles are driven by the model; write "
            "SUMO's FCD, the trace, checkpoints and the summary. Model parameters come from "
            "the learning vType's bridge.* params; extra SUMO options go after --.",
            run_arguments,
            O.run_options,
            passthrough="sumo_args",
        ),
        Command(
            "analyse",
            "metrics table and figures of a run folder or an FCD file",
            "Print the metrics of a run (or FCD file) and write the figures: the mean loss "
            "(Fig. 2), selected encounters (Fig. 1), passing sides over time, and with "
            "--animate a GIF; into <run>/analysis unless --out says otherwise.",
            analyse_arguments,
            O.analyse_options,
        ),
        Command(
            "reproduce",
            "the paper's setting over seeds and the sensitivity sweep, in parallel",
            "Run bridge kinematic for seeds x variants in parallel processes; write a "
            "Markdown table (mean +- sd over seeds) and Fig. 2 averaged over seeds with a band.",
            reproduce_arguments,
            O.reproduce_options,
        ),
        Command(
            "bench",
            "step times of every path with ratios (baseline in the same run)",
            "Time the torch reference (autograd) baseline, the compiled exact step, the "
            "cut-off step, the full loop, ORCA (pyrvo, if installed) and the SUMO-coupled "
            "step, with the process's peak memory after each N (beyond N = 20000 only the "
            "cut-off paths run).",
            bench_arguments,
            O.bench_options,
        ),
        Command(
            "sweep",
            "many runs on Ray from a TOML spec (grid, random, Optuna search), resumable",
            "Expand SPEC.toml into trials, validate every one, run them on a local Ray (or a "
            "cluster with --address) and write results.parquet, table.md and figures; "
            "rerunning into the same --out skips finished trials.",
            sweep_arguments,
            O.sweep_options,
        ),
        Command(
            "compare",
            "policies x scenarios x seeds on paired worlds: table.md, results.parquet, figure",
            compare_help,
            compare_arguments,
            O.compare_options,
        ),
    )
    return {c.name: c for c in table}


#: every subcommand, in the order of ``bridge --help``
COMMANDS: dict[str, Command] = _commands()


def add_command(sub, command: Command) -> argparse.ArgumentParser:
    """``command``'s parser under the subparsers ``sub`` of ``bridge``."""
    p = sub.add_parser(command.name, help=command.help, description=command.description)
    command.arguments(p)
    p.passthrough = command.passthrough
    return p


@cache
def command_parser(name: str) -> Parser:
    """The parser of one command on its own, raising ConfigError on a bad option (what a
    sweep validates a trial with)."""
    c = COMMANDS[name]
    p = Parser(prog=f"bridge {name}", description=c.description, raises=True)
    c.arguments(p)
    p.passthrough = c.passthrough
    return p


def to_options(command: str, parsed: Mapping, check: bool = True):
    """A command's options from its parsed command line.

    Args:
        parsed: ``vars`` of the namespace argparse made (with :data:`GIVEN`).
        check: refuse the combinations the command refuses (``Command.check``).
    """
    values = dict(parsed)
    given = frozenset(values.pop(GIVEN, ()))
    values.pop("command", None)
    c = COMMANDS[command]
    if check and c.check is not None:
        c.check(values, given)
    return c.options(values, given)


def parse_command(name: str, argv: Sequence[str], check: bool = True):
    """``bridge NAME ARGV...``'s options, ConfigError for a bad command line."""
    return to_options(name, vars(command_parser(name).parse_args(list(argv))), check)
