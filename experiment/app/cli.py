"""The ``navstudy`` command: one sub-command per job, each registered by the package that owns it."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from experiment import __version__
from experiment.errors import UserError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="navstudy",
        description="Human-subject studies of perception-aware shared control of a mobile robot.",
    )
    parser.add_argument("--version", action="version", version=f"navstudy {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    # Each package registers its own commands; importing here keeps packages independent of each other.
    from experiment.app import commands as experiment_commands

    experiment_commands.register(sub)
    try:
        from participants import cli as participants_cli
    except ImportError:  # pragma: no cover - package under construction
        participants_cli = None
    if participants_cli is not None and hasattr(participants_cli, "register"):
        participants_cli.register(sub)
    try:
        from analysis import cli as analysis_cli
    except ImportError:  # pragma: no cover - package under construction
        analysis_cli = None
    if analysis_cli is not None and hasattr(analysis_cli, "register"):
        analysis_cli.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code = args.func(args)
    except UserError as exc:
        print(f"navstudy {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"navstudy {args.command}: interrupted", file=sys.stderr)
        return 130
    return int(code or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
