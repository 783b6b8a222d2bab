"""The ``navstudy`` command: one sub-command per job, each registered by the module that owns it."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from importlib import import_module

from analysis.errors import AnalysisError
from experiment import __version__
from experiment.errors import UserError
from participants.errors import ParticipantsError

COMMAND_MODULES = (
    "experiment.app.commands",  # demo, trial, session, devices, export, bench
    "experiment.app.replay_commands",  # replay, inspect
    "experiment.app.protocol_commands",  # protocol
    "experiment.app.station_commands",  # station
    "experiment.app.power_commands",  # power, sweep
    "experiment.app.validate_commands",  # validate
    "participants.cli",  # participants, plan, questionnaire
    "analysis.cli",  # report, anova
)
"""Each module has ``register(sub)``; it is imported only here, so the packages stay independent."""

COMPILING_COMMANDS = frozenset({"demo", "trial", "session", "bench", "power", "sweep", "station", "validate"})
"""Commands that run the controller in this process: the first run after an editable install (or on another
CPU than the wheel's) compiles its numba kernels, which is announced once on stderr."""

PERSON_ERRORS = (UserError, ParticipantsError, AnalysisError)
"""What a person can act on: printed as one line, exit status 2, never a traceback."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="navstudy",
        description="Human-subject studies of perception-aware shared control of a mobile robot.",
    )
    parser.add_argument("--version", action="version", version=f"navstudy {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMAND_MODULES:
        import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command in COMPILING_COMMANDS:
        from experiment.app.precompile import announce_compilation

        announce_compilation()
    try:
        code = args.func(args)
    except PERSON_ERRORS as exc:
        print(f"navstudy {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"navstudy {args.command}: interrupted", file=sys.stderr)
        return 130
    return int(code or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
