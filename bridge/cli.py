"""Command line: ``python -m bridge <command>``.

Arguments are parsed here, once, into frozen config dataclasses; nothing below this
module sees an argparse namespace. Usage and configuration errors print one line and
exit with status 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from bridge.config import ConfigError, ModelConfig, OutputConfig, RunConfig, WorldConfig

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
        "--recurrence", default=defaults.recurrence, help="elman, sync or settle-K"
    )
    g.add_argument(
        "--order", type=int, default=defaults.order, choices=(0, 1),
        help="estimate order of the others in the loss",
    )  # fmt: skip
    g.add_argument(
        "--inputs", default=defaults.inputs, choices=("raw", "log1p"),
        help="stabiliser: log1p feeds sign(phi) log(1+|phi|) of phi1, phi2 to the network",
    )  # fmt: skip
    g.add_argument(
        "--grad-clip", type=float, default=defaults.grad_clip,
        help="stabiliser: per-particle gradient 2-norm cap (off by default)",
    )  # fmt: skip
    g.add_argument("--dtype", default=defaults.dtype, choices=("float64", "float32"))
    g.add_argument("--device", default=defaults.device, help="torch device")


def add_output_flags(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("run and outputs")
    g.add_argument("--steps", type=nonneg_int, default=10000, help="total steps of the run")
    g.add_argument("--seed", type=nonneg_int, default=0, help="random seed")
    g.add_argument("--out", default=None, help="output folder (default: runs/<timestamp>)")
    g.add_argument(
        "--checkpoint-every", type=nonneg_int, default=0,
        help="write checkpoint-<step>.npz every K steps (always at the end)",
    )  # fmt: skip
    g.add_argument("--resume", default=None, metavar="CHECKPOINT", help="continue from it")
    g.add_argument(
        "--trace-every", type=positive_int, default=1, help="keep every K-th step in the trace"
    )
    g.add_argument("--quiet", action="store_true", help="no progress bar, no summary table")


def model_config(a: argparse.Namespace) -> ModelConfig:
    return ModelConfig(
        lambda1=a.lambda1, lambda2=a.lambda2, eta=a.eta, eps=a.eps, recurrence=a.recurrence,
        order=a.order, inputs=a.inputs, grad_clip=a.grad_clip, dtype=a.dtype, device=a.device,
    )  # fmt: skip


def output_config(a: argparse.Namespace) -> OutputConfig:
    return OutputConfig(
        out=a.out, checkpoint_every=a.checkpoint_every, trace_every=a.trace_every, quiet=a.quiet
    )


def build_parser() -> Parser:
    parser = Parser(
        prog="bridge",
        description="Learned autonomous particles (arXiv:2301.10077), standalone and in SUMO.",
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    k = sub.add_parser(
        "kinematic",
        help="the standalone kinematic world of the paper",
        description="Run MODEL.md's standalone world and write trace, FCD, summary.",
    )
    w = WorldConfig()
    g = k.add_argument_group("world")
    g.add_argument("--n", type=int, default=w.n, help="number of particles")
    g.add_argument("--size", type=float, default=w.size, help="side of the square polygon")
    g.add_argument("--car-length", type=float, default=w.car_length)
    g.add_argument("--car-width", type=float, default=w.car_width)
    g.add_argument("--arrival-radius", type=float, default=w.arrival_radius)
    add_model_flags(k, ModelConfig())
    add_output_flags(k)
    k.set_defaults(handler=cmd_kinematic)
    return parser


def cmd_kinematic(a: argparse.Namespace) -> int:
    from bridge.coupling import Coupling, kinematic_world, resume_kinematic
    from bridge.recording import FcdWriter
    from bridge.runner import default_out, execute, prepare_out, summary_table

    output = output_config(a)
    if a.resume is not None:
        ckpt = Path(a.resume)
        try:
            arrays, _, saved = Coupling.load_state(ckpt)
        except (OSError, ValueError, KeyError) as e:
            raise ConfigError(f"cannot read checkpoint {ckpt}: {e}") from None
        config = RunConfig(
            model=saved.model, world=saved.world, output=output, steps=a.steps, seed=saved.seed
        )
        start = int(arrays["step"])
        if config.steps < start:
            raise ConfigError(f"--steps {config.steps} is before the checkpoint's step {start}")
        out = prepare_out(Path(a.out) if a.out else ckpt.parent, resuming=True)
    else:
        world = WorldConfig(
            n=a.n, size=a.size, car_length=a.car_length, car_width=a.car_width,
            arrival_radius=a.arrival_radius,
        )  # fmt: skip
        config = RunConfig(model_config(a), world, output, steps=a.steps, seed=a.seed)
        start = 0
        out = prepare_out(Path(a.out) if a.out else default_out(), resuming=False)
    o = config.output
    fcd = FcdWriter(
        out, o.flush_every, o.trace_every,
        resume_time=start * config.model.eps if start else None,
    )  # fmt: skip

    def make(trace):
        try:
            if a.resume is not None:
                return resume_kinematic(Path(a.resume), config, trace=trace, fcd=fcd)
            return kinematic_world(config, trace=trace, fcd=fcd)
        except BaseException:
            fcd.abandon()
            raise

    result = execute(make, config, out, start_step=start, backend_name="kinematic")
    return report(result, o.quiet, summary_table)


def report(result, quiet: bool, table) -> int:
    if not quiet:
        print(table(result.summary))
        print(f"outputs in {result.out}")
    if result.status == "diverged":
        print(f"bridge: error: {result.message} (outputs so far kept in {result.out})",
              file=sys.stderr)  # fmt: skip
        return EXIT_FAILED
    if result.status == "interrupted":
        print(f"bridge: {result.message}; resume from the last checkpoint in {result.out}",
              file=sys.stderr)  # fmt: skip
        return EXIT_INTERRUPTED
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.handler(args)
    except ConfigError as e:
        print(f"bridge {args.command}: error: {e}", file=sys.stderr)
        return EXIT_USAGE
