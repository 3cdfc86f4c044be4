"""Command line: ``python -m bridge <command>``; it parses and dispatches, nothing else.

The flags are :mod:`bridge.experiments.flags`' vocabulary; the parsed line becomes the
command's frozen options (:mod:`bridge.experiments.options`) here, once, and the command
body gets those, never an argparse namespace. The bodies are named in :data:`HANDLERS`
and imported when their command runs, so that ``bridge run`` imports neither pandas nor
Ray nor matplotlib. Usage and configuration errors print one line and exit with status 2.
"""

from __future__ import annotations

import importlib
import logging
import os
import sys
from collections.abc import Callable

from bridge.core.errors import ConfigError
from bridge.core.jit import LOG
from bridge.experiments import flags

#: each command's body as ``"module:function"``, taking the command's options and
#: returning the exit status
HANDLERS = {
    "kinematic": "bridge.experiments.runs:kinematic_command",
    "run": "bridge.experiments.runs:run_command",
    "analyse": "bridge.experiments.analyse:analyse_command",
    "reproduce": "bridge.experiments.reproduce:reproduce_command",
    "bench": "bridge.experiments.bench:bench_command",
    "sweep": "bridge.experiments.sweep_command:sweep_command",
    "compare": "bridge.experiments.compare:compare_command",
}


def build_parser() -> flags.Parser:
    """``bridge`` and its subcommands (:data:`bridge.experiments.flags.COMMANDS`)."""
    parser = flags.Parser(
        prog="bridge",
        description="Learned autonomous particles (arXiv:2301.10077), standalone and in SUMO.",
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=flags.Parser)
    for command in flags.COMMANDS.values():
        flags.add_command(sub, command)
    return parser


def handler(command: str) -> Callable[[object], int]:
    """The body of ``command``, imported now."""
    module, _, name = HANDLERS[command].partition(":")
    return getattr(importlib.import_module(module), name)


class _Stderr(logging.Handler):
    """Log lines, bare, on the ``sys.stderr`` of the moment (not the one at set-up)."""

    def emit(self, record: logging.LogRecord) -> None:
        print(self.format(record), file=sys.stderr, flush=True)


def show_log(quiet: bool) -> None:
    """bridge's INFO lines (``bridge.core.jit.LOG``: "compiling kernels ...") on stderr, or
    only its warnings with ``--quiet``."""
    if not any(isinstance(h, _Stderr) for h in LOG.handlers):
        LOG.addHandler(_Stderr())
    LOG.setLevel(logging.WARNING if quiet else logging.INFO)


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("OMP_WAIT_POLICY", flags.OMP_WAIT_POLICY)  # before libgomp loads
    args = build_parser().parse_args(argv)
    show_log(bool(getattr(args, "quiet", False)))
    try:
        options = flags.to_options(args.command, vars(args))
        return handler(args.command)(options)
    except ConfigError as e:
        print(f"bridge {args.command}: error: {e}", file=sys.stderr)
        return flags.EXIT_USAGE
