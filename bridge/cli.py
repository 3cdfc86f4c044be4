"""Command line: ``python -m bridge <command>``.

Arguments are parsed here, once, into frozen config dataclasses; nothing below this
module sees an argparse namespace. Usage and configuration errors print one line and
exit with status 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import sys
from pathlib import Path

from bridge.core.config import ModelConfig, OutputConfig, RunConfig, WorldConfig
from bridge.core.errors import ConfigError

EXIT_USAGE = 2
EXIT_FAILED = 1
EXIT_INTERRUPTED = 130


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage dump) and defaults in every --help."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", argparse.ArgumentDefaultsHelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str):
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(EXIT_USAGE)

    #: dest that collects everything after a ``--`` (``bridge run CFG ... -- SUMO options``);
    #: argparse alone cannot, once a positional before the options was consumed.
    passthrough: str | None = None

    def parse_known_args(self, args=None, namespace=None):
        if self.passthrough is not None and args is not None and "--" in args:
            args = list(args)
            cut = args.index("--")
            namespace, extras = super().parse_known_args(args[:cut], namespace)
            setattr(namespace, self.passthrough, args[cut + 1 :])
            return namespace, extras
        return super().parse_known_args(args, namespace)


def positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return v


def nonneg_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}")
    return v


def add_model_flags(p: argparse.ArgumentParser, defaults: ModelConfig) -> None:
    g = p.add_argument_group("model (MODEL.md)")
    g.add_argument("--lambda1", type=float, default=defaults.lambda1, help="phi1 weight")
    g.add_argument("--lambda2", type=float, default=defaults.lambda2, help="phi2 weight")
    g.add_argument("--eta", type=float, default=defaults.eta, help="learning rate")
    g.add_argument("--eps", type=float, default=defaults.eps, help="time step")
    g.add_argument(
        "--recurrence",
        default=defaults.recurrence,
        help="elman, sync or settle-K. Parameters of the 754 that a one-step gradient can "
        "train: elman 754, sync 58 (output rows only), settle-1 10, settle-2 at most 178 "
        "(never W_hh), settle-K with K >= 3 754 (summary.json: trainable_parameters)",
    )
    g.add_argument(
        "--order",
        type=int,
        default=defaults.order,
        choices=(0, 1),
        help="estimate order of the others in the loss",
    )
    g.add_argument(
        "--inputs",
        default=defaults.inputs,
        choices=("raw", "log1p"),
        help="stabiliser: log1p feeds sign(phi) log(1+|phi|) of phi1, phi2 to the network",
    )
    g.add_argument(
        "--grad-clip",
        type=float,
        default=defaults.grad_clip,
        help="stabiliser: per-particle gradient 2-norm cap (off by default)",
    )
    g.add_argument(
        "--speed-floor",
        type=float,
        default=defaults.speed_floor,
        help="study option: slowest speed as a share of v_max, in [0, 0.5] (0.5: the paper, "
        "cars never slow below half speed; 0: they can stop)",
    )
    g.add_argument(
        "--extent",
        type=float,
        default=defaults.extent,
        help="study option: size-aware distance, pair terms use the gap |dr| - extent "
        "(0: the paper's centre distances)",
    )
    g.add_argument(
        "--grad-steps",
        type=positive_int,
        default=defaults.grad_steps,
        help="study option: gradient steps per time step (1: the paper)",
    )
    g.add_argument("--dtype", default=defaults.dtype, choices=("float64", "float32"))
    g.add_argument("--device", default=defaults.device, help="torch device")
    g.add_argument(
        "--kernel",
        default=defaults.kernel,
        choices=("auto", "numba", "torch"),
        help="auto: compiled numba kernel on the CPU, torch (autograd reference) elsewhere",
    )
    g.add_argument(
        "--cutoff",
        type=float,
        default=defaults.cutoff,
        help="neighbour cut-off radius (opt-in approximation; default: exact all-pairs)",
    )


def add_policy_flags(p: argparse.ArgumentParser) -> None:
    from bridge.core import variants
    from bridge.policies import registry as policy

    g = p.add_argument_group("policy (what drives the cars)")
    g.add_argument(
        "--policy", default="learned", metavar="NAME", help="one of: " + policy.help_text()
    )
    g.add_argument(
        "--variant",
        default=None,
        metavar="NAME",
        help="a named set of model options: " + variants.help_text(),
    )
    g.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a policy parameter, e.g. --set orca.time_horizon=50 (keys and defaults above)",
    )
    g.add_argument(
        "--evaluate",
        action="store_true",
        help="also report near misses (TTC < 50 steps), trip-time and path-length "
        "ratios to free flow and deadlock (bridge.sim.evaluation)",
    )


def policy_config(name: str, overrides: list[str], origin: str = "--set"):
    """The policy section from ``--policy`` and ``--set KEY=VALUE`` items."""
    from bridge.policies.registry import policy_config as make

    params = {}
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep:
            raise ConfigError(f"{origin} expects KEY=VALUE, got {item!r}")
        params[key.strip()] = value.strip()
    return make(name, params.items(), origin)


def apply_variant(model: ModelConfig, name: str | None) -> ModelConfig:
    """``--variant NAME`` over the model flags; a flag given with another value than the
    variant's is an error."""
    if name is None:
        return model
    from bridge.core.variants import get_variant

    defaults = ModelConfig()
    explicit = {
        f.name: getattr(model, f.name)
        for f in dataclasses.fields(model)
        if getattr(model, f.name) != getattr(defaults, f.name)
    }
    return get_variant(name).apply(model, explicit)


def add_output_flags(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("run and outputs")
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


def model_config(a: argparse.Namespace) -> ModelConfig:
    return ModelConfig(
        lambda1=a.lambda1,
        lambda2=a.lambda2,
        eta=a.eta,
        eps=a.eps,
        recurrence=a.recurrence,
        order=a.order,
        inputs=a.inputs,
        grad_clip=a.grad_clip,
        speed_floor=a.speed_floor,
        extent=a.extent,
        grad_steps=a.grad_steps,
        dtype=a.dtype,
        device=a.device,
        kernel=a.kernel,
        cutoff=a.cutoff,
    )


def output_config(a: argparse.Namespace) -> OutputConfig:
    return OutputConfig(
        out=a.out,
        checkpoint_every=a.checkpoint_every,
        keep_checkpoints=a.keep_checkpoints,
        trace_every=a.trace_every,
        quiet=a.quiet,
    )


def build_parser() -> Parser:
    parser = Parser(
        prog="bridge",
        description="Learned autonomous particles (arXiv:2301.10077), standalone and in SUMO.",
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    k = sub.add_parser(
        "kinematic",
        help="the standalone kinematic world (the paper's model as pinned in MODEL.md)",
        description="Run MODEL.md's standalone world and write trace, FCD, summary. It "
        "implements the paper's model as MODEL.md pins it; it does not reproduce all of "
        "the paper's results (see the README's findings).",
    )
    w = WorldConfig()
    g = k.add_argument_group("world")
    g.add_argument("--n", type=int, default=w.n, help="number of particles")
    g.add_argument("--size", type=float, default=w.size, help="side of the square polygon")
    g.add_argument("--car-length", type=float, default=w.car_length)
    g.add_argument("--car-width", type=float, default=w.car_width)
    g.add_argument("--arrival-radius", type=float, default=w.arrival_radius)
    g.add_argument(
        "--spawn-clearance",
        type=float,
        default=None,
        metavar="D",
        help="no two spawns closer than D (default: the car length, MODEL.md; cars may then "
        "start overlapping at a corner: the car's diagonal, 297.3, prevents it)",
    )
    add_model_flags(k, ModelConfig())
    add_output_flags(k)
    add_policy_flags(k)
    k.add_argument(
        "--preset",
        default=None,
        metavar="NAME",
        help="deterministic encounter set-up of Fig. 1 instead of the random spawn: alone, "
        "head-on, head-on-opposite-rules, three-way; benchmarks circle-12, circle-24, cross-2x5 "
        "(sets --n and --size; try --steps 2500)",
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
    from bridge.sim.layout import ON_ARRIVAL

    k.add_argument(
        "--on-arrival",
        default=None,
        choices=ON_ARRIVAL,
        help="with --preset: what every car does at its last goal (default: the preset's "
        "own; bridge compare runs the encounter presets with leave)",
    )
    # defaults a --scenario replaces by its own (its <end> and <seed>) unless given
    k.set_defaults(handler=cmd_kinematic, steps=Default(10000), seed=Default(0))
    add_run_parser(sub)
    add_analysis_parsers(sub)
    add_bench_parser(sub)
    add_sweep_parser(sub)
    add_compare_parser(sub)
    return parser


def add_sweep_parser(sub) -> None:
    """``bridge sweep SPEC.toml`` (issue 10)."""
    from bridge.experiments.sweep import add_sweep_flags

    s = sub.add_parser(
        "sweep",
        help="many runs on Ray from a TOML spec (grid, random, Optuna search), resumable",
        description="Expand SPEC.toml into trials, validate every one, run them on a local "
        "Ray (or a cluster with --address) and write results.parquet, table.md and figures; "
        "rerunning into the same --out skips finished trials.",
    )
    add_sweep_flags(s)
    s.set_defaults(handler=cmd_sweep)


def cmd_sweep(a: argparse.Namespace) -> int:
    from bridge.experiments.sweep import sweep_command

    return sweep_command(a)


def add_compare_parser(sub) -> None:
    """``bridge compare`` (issue 9)."""
    from bridge.core import variants
    from bridge.experiments import compare
    from bridge.experiments.sweep import add_engine_flags
    from bridge.policies import registry as policy

    c = sub.add_parser(
        "compare",
        help="policies x scenarios x seeds on paired worlds: table.md, results.parquet, figure",
        description="Run every policy on every scenario for every seed (the same spawns and "
        "destinations under every policy) and write table.md (mean +- sd over seeds), "
        "results.parquet (one row per run) and compare.png. Every run is a bridge kinematic "
        "run in a Ray worker (the bridge sweep engine), with its folder under --out; "
        "rerunning into the same --out runs only the trials not finished there. Policies: "
        + policy.help_text()
        + ". Variants of the learned model: "
        + variants.help_text()
        + ". Scenarios: "
        + ", ".join(compare.scenario_names())
        + ".",
    )
    c.add_argument("--policies", default=compare.DEFAULT_POLICIES, help="comma-separated")
    c.add_argument("--scenarios", default=compare.DEFAULT_SCENARIOS, help="comma-separated")
    c.add_argument("--seeds", type=positive_int, default=5, help="seeds 0 .. N-1")
    c.add_argument(
        "--steps",
        type=positive_int,
        default=None,
        help="total steps of every run (default: each scenario's own length)",
    )
    c.add_argument(
        "--out",
        default=None,
        help="comparison folder (default: runs/compare-<time>); rerunning into "
        "the same folder runs only the trials not finished there",
    )
    add_engine_flags(c)
    c.add_argument("--quiet", action="store_true", help="no progress bar, no table")
    c.set_defaults(handler=cmd_compare)


def cmd_compare(a: argparse.Namespace) -> int:
    from bridge.experiments import compare
    from bridge.sim.runner import default_out

    def items(text):
        return [x.strip() for x in text.split(",") if x.strip()]

    from bridge.experiments.sweep import check_engine_flags

    check_engine_flags(a)
    trials = compare.expand(items(a.policies), items(a.scenarios), list(range(a.seeds)), a.steps)
    stamp = default_out()
    out = Path(a.out) if a.out else stamp.with_name("compare-" + stamp.name)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} exists and is not a folder")
    compare.check_libraries(items(a.policies))  # before the first run, not after an hour
    try:
        rows = compare.compare(trials, out, a.address, a.cpus, a.timeout, a.quiet)
    except KeyboardInterrupt:
        print(
            f"bridge compare: interrupted; finished trials are kept in {out} (rerun the "
            "same command to continue)",
            file=sys.stderr,
        )
        return 130
    from bridge.experiments.sweep import STATUSES

    counts = {s: sum(r["status"] == s for r in rows) for s in STATUSES}
    if not a.quiet:
        print((out / "table.md").read_text())
        print(
            f"{len(rows)} trials: "
            + ", ".join(f"{v} {k}" for k, v in counts.items())
            + f"; outputs in {out}"
        )
    return 1 if counts["failed"] else 0  # as bridge sweep: a timeout is a result


def add_bench_parser(sub) -> None:
    """``bridge bench`` (issue 5)."""
    b = sub.add_parser(
        "bench",
        help="step times of every path with ratios (baseline in the same run)",
        description="Time the torch reference (autograd) baseline, the compiled exact step, "
        "the cut-off step, the full loop, ORCA (pyrvo, if installed) and the SUMO-coupled "
        "step, with the process's peak memory after each N (beyond N = 20000 only the "
        "cut-off paths run).",
    )
    b.add_argument("--n", default="50,1000,10000,100000", help="comma-separated particle counts")
    b.add_argument("--quick", action="store_true", help="fewer repeats")
    b.add_argument("--json", default=None, metavar="FILE", help="also write the results here")
    b.set_defaults(handler=cmd_bench)


def cmd_bench(a: argparse.Namespace) -> int:
    from bridge.experiments.bench import run_bench

    try:
        ns = [int(x) for x in a.n.split(",") if x.strip()]
    except ValueError:
        raise ConfigError(f"--n takes comma-separated integers, got {a.n!r}") from None
    if not ns or min(ns) < 2:
        raise ConfigError(f"--n needs particle counts >= 2, got {a.n!r}")
    print(run_bench(ns, a.quick, Path(a.json) if a.json else None))
    return 0


def add_analysis_parsers(sub) -> None:
    """``bridge analyse`` and ``bridge reproduce`` (issue 4)."""
    from bridge.experiments.reproduce import add_reproduce_flags

    an = sub.add_parser(
        "analyse",
        help="metrics table and figures of a run folder or an FCD file",
        description="Print the metrics of a run (or FCD file) and write the figures: the mean "
        "loss (Fig. 2), selected encounters (Fig. 1), passing sides over time, and with "
        "--animate a GIF.",
    )
    an.add_argument("path", metavar="RUN_DIR_OR_FCD", help="run folder or FCD .xml/.csv/.parquet")
    an.add_argument("--out", default=None, help="figure folder (default: <run>/analysis)")
    an.add_argument("--encounters", type=positive_int, default=4, help="encounters to draw")
    an.add_argument("--animate", action="store_true", help="also write animation.gif")
    an.add_argument("--stride", type=positive_int, default=10, help="animation frame stride")
    g = an.add_argument_group(
        "geometry of an FCD file",
        "SUMO FCD whose types are all SUMO's built-in ones (DEFAULT_VEHTYPE, DEFAULT_PEDTYPE, "
        "...) or vTypes of --vtypes is analysed in metres with each type's length and width; "
        "any other FCD (the standalone world's) with --car-length x --car-width",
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
        help="every vehicle's length in the FCD's units (default 260)",
    )
    g.add_argument(
        "--car-width",
        type=float,
        default=None,
        help="every vehicle's width in the FCD's units (default 140)",
    )
    an.set_defaults(handler=cmd_analyse)
    rp = sub.add_parser(
        "reproduce",
        help="the paper's setting over seeds and the sensitivity sweep, in parallel",
        description="Run bridge kinematic for seeds x variants in parallel processes; write a "
        "Markdown table (mean +- sd over seeds) and Fig. 2 averaged over seeds with a band.",
    )
    add_reproduce_flags(rp)
    rp.set_defaults(handler=cmd_reproduce)


def cmd_analyse(a: argparse.Namespace) -> int:
    from bridge.experiments.reproduce import analyse_command

    return analyse_command(a)


def cmd_reproduce(a: argparse.Namespace) -> int:
    from bridge.experiments.reproduce import reproduce_command

    return reproduce_command(a)


def add_run_parser(sub) -> None:
    """``bridge run CFG``: the SUMO co-simulation (issue 3)."""
    r = sub.add_parser(
        "run",
        help="co-simulate with SUMO: python -m bridge run scenarios/polygon.sumocfg",
        description="Run a SUMO scenario whose learning vehicles are driven by the model; "
        "write SUMO's FCD, the trace, checkpoints and the summary. Model parameters come "
        "from the learning vType's bridge.* params; extra SUMO options go after --.",
    )
    r.add_argument("config", metavar="CFG", help="the scenario's .sumocfg")
    r.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a bridge.* parameter (model units), e.g. --set lambda1=3e7; "
        "--set policy=NAME drives every learning vType by that policy; policy parameters "
        "as in bridge kinematic --help (--set orca.time_horizon=50)",
    )
    r.add_argument(
        "--evaluate",
        action="store_true",
        help="also report near misses, trip-time and path-length ratios and "
        "deadlock (bridge.sim.evaluation)",
    )
    r.add_argument(
        "--gui",
        action="store_true",
        help="watch it live: the same run through TraCI in sumo-gui (needs a display), "
        "each learner's destination drawn as a disk in its colour",
    )
    add_output_flags(r)
    # None: the sumocfg decides (its <seed>; its <end> - <begin> in steps).
    r.set_defaults(handler=cmd_run, seed=None, steps=None, sumo_args=[])
    r.passthrough = "sumo_args"


def cmd_kinematic(a: argparse.Namespace) -> int:
    from bridge.sim.coupling import Coupling, kinematic_world, resume_kinematic
    from bridge.sim.recording import FcdWriter
    from bridge.sim.runner import default_out, execute, prepare_out, summary_table

    output = output_config(a)
    initial, extra, entering = None, {}, {}
    if a.scenario is not None:
        config, initial, extra, entering = kinematic_scenario(a, output)
    if a.resume is not None and (a.policy != "learned" or a.variant or a.overrides):
        raise ConfigError(
            "--policy, --variant and --set cannot change a resumed run (it keeps "
            "the checkpoint's configuration)"
        )
    if a.resume is not None and a.preset is not None:
        raise ConfigError("--preset and --resume exclude each other (a checkpoint has its state)")
    if a.on_arrival is not None and a.preset is None:
        raise ConfigError("--on-arrival needs --preset (the random spawn redraws destinations)")
    if a.resume is not None:
        ckpt = Path(a.resume)
        try:
            arrays, _, saved = Coupling.load_state(ckpt)
        except (OSError, ValueError, KeyError) as e:
            raise ConfigError(f"cannot read checkpoint {ckpt}: {e}") from None
        config = RunConfig(
            model=saved.model,
            world=saved.world,
            output=output,
            steps=a.steps,
            seed=saved.seed,
            policy=saved.policy,
        )
        start = int(arrays["step"])
        if config.steps < start:
            raise ConfigError(f"--steps {config.steps} is before the checkpoint's step {start}")
        out = prepare_out(Path(a.out) if a.out else ckpt.parent, resuming=True)
    elif a.scenario is not None:
        start = 0
        out = prepare_out(Path(a.out) if a.out else default_out(), resuming=False)
    else:
        world = WorldConfig(
            n=a.n,
            size=a.size,
            car_length=a.car_length,
            car_width=a.car_width,
            arrival_radius=a.arrival_radius,
            spawn_clearance=a.spawn_clearance,
        )
        model = apply_variant(model_config(a), a.variant)
        config = RunConfig(
            model,
            world,
            output,
            steps=a.steps,
            seed=a.seed,
            policy=policy_config(a.policy, a.overrides),
        )
        if a.variant is not None:
            extra["variant"] = a.variant
        if a.preset is not None:
            from bridge.sim.presets import preset_run

            config, initial, info = preset_run(a.preset, config)
            if a.on_arrival is not None:
                initial = dataclasses.replace(initial, on_arrival=a.on_arrival)
                info["preset"]["on_arrival"] = a.on_arrival
            extra.update(info)
        start = 0
        out = prepare_out(Path(a.out) if a.out else default_out(), resuming=False)
    o = config.output
    fcd = FcdWriter(
        out,
        o.flush_every,
        o.trace_every,
        resume_time=start * config.model.eps if start else None,
    )

    def make(trace):
        try:
            if a.resume is not None:
                return resume_kinematic(Path(a.resume), config, trace=trace, fcd=fcd)
            return kinematic_world(
                config, trace=trace, fcd=fcd, initial=initial, evaluate=a.evaluate, **entering
            )
        except BaseException:
            fcd.abandon()
            raise

    result = execute(
        make, config, out, start_step=start, backend_name="kinematic", extra_summary=extra
    )
    return report(result, o.quiet, summary_table)


class Default(int):
    """A flag's default value, told apart from the same value given on the command line."""


# flags whose values a scenario gives (its vType's bridge.* params, its polygon, its car)
SCENARIO_GIVES = (
    "n",
    "size",
    "car_length",
    "car_width",
    "arrival_radius",
    "spawn_clearance",
    "preset",
    "resume",
    "variant",
    "policy",
    "lambda1",
    "lambda2",
    "eta",
    "eps",
    "recurrence",
    "order",
    "inputs",
    "grad_clip",
    "speed_floor",
    "extent",
    "grad_steps",
    "dtype",
    "device",
    "kernel",
    "cutoff",
)


def kinematic_scenario(a: argparse.Namespace, output: OutputConfig):
    """``bridge kinematic --scenario CFG``: the scenario's learners and polygon in the
    standalone world, entering as SUMO departs them. Returns ``(config, layout or None,
    summary extras, kinematic_world's departures and stays)``."""
    from bridge.sumo.scenario import Departures, load_scenario, resolve

    defaults = vars(build_parser().parse_args(["kinematic"]))
    for name in SCENARIO_GIVES:
        if getattr(a, name) != defaults[name]:
            flag = "--" + name.replace("_", "-")
            raise ConfigError(
                f"{flag} cannot be combined with --scenario (its files give "
                "it; override a bridge.* param with --set KEY=VALUE)"
            )
    scenario = load_scenario(a.scenario)
    given = {
        k: None if isinstance(getattr(a, k), Default) else getattr(a, k) for k in ("seed", "steps")
    }
    run = resolve(scenario, a.overrides, **given, output=output)
    if len(set((run.policy_of_type or {}).values())) > 1:
        raise ConfigError(
            f"{a.scenario}: learning vTypes with different bridge.policy run "
            "only in bridge run (the standalone world has no vTypes)"
        )
    extra = {
        "scenario": str(Path(a.scenario)),
        "scale_m": run.scale.metres,
        "scale_s": run.scale.seconds,
    }
    if scenario.layouts:
        extra["scenario_ids"] = [lay.id for lay in scenario.layouts]
    if run.preset is not None:
        extra["preset"] = run.preset
    if run.lambdas is not None:
        extra["lambdas"] = run.lambdas
    departures = Departures.of(scenario, run.stay)
    notes = list(run.warnings)
    if notes:
        extra["warnings"] = notes
    for note in notes:
        print(f"bridge kinematic: warning: {note}", file=sys.stderr)
    return run.config, run.initial, extra, {"departures": departures}


def cmd_run(a: argparse.Namespace) -> int:
    from bridge.sim.runner import execute, prepare_out, summary_table
    from bridge.sumo.backend import SumoError

    if a.gui and not os.environ.get("DISPLAY"):
        raise ConfigError(
            "--gui needs a display and $DISPLAY is not set (e.g. run under xvfb-run, or drop --gui)"
        )
    run, resume, target = sumo_run_config(a)
    config = run.config
    existed = target.exists()
    out = prepare_out(target, resuming=resume is not None)
    # SUMO restarts and writes its FCD from the checkpoint's time on: keep the earlier
    # frames aside and join both when the run ends.
    fcd_before = out / "fcd.before-resume.parquet"
    if resume is not None and (out / "fcd.parquet").exists():
        os.replace(out / "fcd.parquet", fcd_before)
    started = []

    def make(trace):
        coupling = sumo_coupling(run, resume, out, trace, a)
        started.append(True)
        return coupling

    def discard():
        """A run that never started leaves no outputs (execute drops its trace)."""
        (out / "fcd.parquet").unlink(missing_ok=True)
        if fcd_before.exists():
            os.replace(fcd_before, out / "fcd.parquet")
        if not existed and out.is_dir() and not any(out.iterdir()):
            out.rmdir()

    start = 0 if resume is None else resume["step"]
    try:
        result = execute(
            make,
            config,
            out,
            start_step=start,
            backend_name="sumo",
            extra_summary=sumo_run_summary(a, run),
        )
    except SumoError as e:  # SUMO failed while starting: nothing ran
        if not started:
            discard()
            raise ConfigError(str(e)) from None
        raise
    except BaseException:
        if not started:
            discard()
        raise
    finally:
        if started and fcd_before.exists():  # SUMO has closed: its FCD is complete
            join_fcd(fcd_before, out / "fcd.parquet", resume["time"])
    return report(result, config.output.quiet, summary_table)


def sumo_run_config(a: argparse.Namespace):
    """``bridge run``'s resolved scenario, the checkpoint to resume (or None) and the
    output folder; ConfigError for a checkpoint that does not fit the scenario."""
    from bridge.sim.runner import default_out
    from bridge.sumo.scenario import load_scenario, resolve

    output = output_config(a)
    if a.resume is None:
        run = resolve(
            load_scenario(a.config), a.overrides, seed=a.seed, steps=a.steps, output=output
        )
        return run, None, Path(a.out) if a.out else default_out()
    resume = load_sumo_checkpoint(Path(a.resume), a)
    saved = resume["config"]
    run = resolve(load_scenario(a.config), [], seed=saved.seed, steps=a.steps, output=output)
    if run.config.world != saved.world:
        raise ConfigError(
            f"checkpoint {a.resume} is not from a run of {a.config} (its world differs)"
        )
    run = dataclasses.replace(
        run,
        config=RunConfig(
            saved.model,
            saved.world,
            output,
            steps=run.config.steps,
            seed=saved.seed,
            policy=saved.policy,
        ),
    )
    if run.config.steps < resume["step"]:
        raise ConfigError(
            f"--steps {run.config.steps} is before the checkpoint's step {resume['step']}"
        )
    return run, resume, Path(a.out) if a.out else Path(a.resume).parent


def sumo_run_summary(a: argparse.Namespace, run) -> dict:
    """What ``summary.json`` records of the scenario beyond the run's configuration (and
    the scenario's warnings, said on stderr once)."""
    extra = {
        "scenario": str(Path(a.config)),
        "sumo_args": list(a.sumo_args),
        "scale_m": run.scale.metres,
        "scale_s": run.scale.seconds,
        "stay_s": run.stay,
    }
    if run.preset is not None:
        extra["preset"] = run.preset
    if run.lambdas is not None:
        extra["lambdas"] = run.lambdas
    if run.warnings:
        extra["warnings"] = list(run.warnings)
    for note in run.warnings:
        print(f"bridge run: warning: {note}", file=sys.stderr)
    if run.policy_of_type:
        extra["policy_of_type"] = run.policy_of_type
    return extra


def sumo_coupling(run, resume: dict | None, out: Path, trace, a: argparse.Namespace):
    """SUMO started on the scenario (or stepped on to the checkpoint and the learners put
    back) and the loop around it; SUMO is closed again if anything fails."""
    from bridge.sim.coupling import Coupling
    from bridge.sumo.backend import SumoBackend

    config = run.config
    backend = None
    try:
        backend = SumoBackend(
            run,
            out,
            config.output.trace_every,
            a.sumo_args,
            gui=a.gui,
            fcd_begin=None if resume is None else resume["time"],
        )
        show = backend.show_destinations if a.gui else None
        assign = run.assign(backend.type_of)
        if resume is None:
            return Coupling(
                backend,
                config,
                trace=trace,
                initial=run.initial,
                on_destinations=show,
                assign=assign,
                evaluate=a.evaluate,
            )
        arr = resume["arrays"]
        parked = resume["meta"].get("backend", {}).get("parked")
        backend.resume_at(
            resume["time"],
            arr["ids"],
            arr["r"],
            arr["v"],
            arr["heading"],
            resume["pending"],
            parked,
        )
        return Coupling(
            backend,
            config,
            trace=trace,
            on_destinations=show,
            state=Coupling.restored_state(arr, resume["meta"], config),
            assign=assign,
        )
    except BaseException:
        if backend is not None:
            backend.close()
        raise


def load_sumo_checkpoint(path: Path, a: argparse.Namespace) -> dict:
    """A ``bridge run`` checkpoint: arrays, meta, config, step, SUMO time, pending ids."""
    from bridge.sim.coupling import Coupling

    if a.overrides:
        raise ConfigError(
            "--set cannot change a resumed run (it keeps the checkpoint's configuration)"
        )
    try:
        arrays, meta, saved = Coupling.load_state(path)
    except (OSError, ValueError, KeyError) as e:
        raise ConfigError(f"cannot read checkpoint {path}: {e}") from None
    return {
        "arrays": arrays,
        "meta": meta,
        "config": saved,
        "step": int(arrays["step"]),
        "time": float(meta["time"]),
        "pending": list(meta.get("pending", [])),
    }


def join_fcd(before: Path, after: Path, time: float) -> None:
    """SUMO's FCD of a resumed run: the earlier run's frames before ``time``, then the
    resumed run's, written atomically; ``before`` is removed."""
    import itertools

    import pyarrow.compute as pc

    from bridge.sim.recording import parquet_batches, write_parquet

    schema, old = parquet_batches(before)
    earlier = (b.filter(pc.less(b["timestep_time"], time - 1e-9)) for b in old)
    later = parquet_batches(after)[1] if after.exists() else ()
    write_parquet(after, schema, itertools.chain(earlier, later))
    before.unlink()


def report(result, quiet: bool, table) -> int:
    if not quiet:
        print(table(result.summary))
        print(f"outputs in {result.out}")
    if result.status == "error":
        print(
            f"bridge: error: {result.message} (outputs so far kept in {result.out})",
            file=sys.stderr,
        )
        return EXIT_FAILED
    if result.status == "diverged":
        print(
            f"bridge: error: {result.message} (outputs so far kept in {result.out})",
            file=sys.stderr,
        )
        return EXIT_FAILED
    if result.status == "interrupted":
        print(
            f"bridge: {result.message}; resume from the last checkpoint in {result.out}",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    return 0


# The compiled kernel's parallel step (above 40 000 pairs: N > 200) runs on numba's OpenMP
# layer, libgomp, which reads its wait policy once, when it loads. By default a worker
# keeps spinning after each parallel region, competing for the core with the loop's
# single-threaded work that follows (SUMO's step, write-back, bookkeeping): at N = 1000 the
# SUMO-coupled step took 20 ms spinning and 12.5 ms waiting passively on the project's
# 2-core machine (bench.md). It changes no result (the parallel step is bit-identical to
# the serial one); a policy set in the environment stands.
OMP_WAIT_POLICY = "PASSIVE"


class _Stderr(logging.Handler):
    """Log lines, bare, on the ``sys.stderr`` of the moment (not the one at set-up)."""

    def emit(self, record: logging.LogRecord) -> None:
        print(self.format(record), file=sys.stderr, flush=True)


def show_log(quiet: bool) -> None:
    """bridge's INFO lines (``bridge.core.jit.LOG``: "compiling kernels ...") on stderr, or
    only its warnings with ``--quiet``."""
    from bridge.core.jit import LOG as log

    if not any(isinstance(h, _Stderr) for h in log.handlers):
        log.addHandler(_Stderr())
    log.setLevel(logging.WARNING if quiet else logging.INFO)


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("OMP_WAIT_POLICY", OMP_WAIT_POLICY)  # before libgomp loads
    parser = build_parser()
    args = parser.parse_args(argv)
    show_log(bool(getattr(args, "quiet", False)))
    try:
        return args.handler(args)
    except ConfigError as e:
        print(f"bridge {args.command}: error: {e}", file=sys.stderr)
        return EXIT_USAGE
