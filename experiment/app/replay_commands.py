"""The ``navstudy replay`` and ``navstudy inspect`` sub-commands.

``navstudy replay FILE.mcap``
    watch (default): write a self-contained HTML player beside the log (``FILE.html``, or ``--html OUT``;
    replaced if it exists: it is derived from the log), ``--open`` it in the browser; ``--gif OUT``
    exports a short animation (alone, it writes only the GIF).
``navstudy replay FILE.mcap --verify``
    re-simulate the trial from its logged protocol, condition, seed and operator input and compare every
    message; prints "identical" or the first difference; exit status 1 on a difference.
``navstudy replay FILE.mcap --as-condition C --out NEW.mcap``
    feed the logged operator input open loop to the controller under condition C; write a new trial file
    marked as counterfactual and print both trials' metrics side by side (and what that does not mean).
``navstudy inspect FILE.mcap [--json]``
    who, what, how long, complete or salvaged, channels with message counts, metrics, salvage notes.

A person's mistake (no such file, not MCAP, not a navstudy log, an output that exists) is one line on
stderr and exit status 2 (``experiment.errors.UserError``).
"""

from __future__ import annotations

import argparse
import os
import sys
import webbrowser
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from tqdm import tqdm

from experiment.control.conditions import CONDITIONS
from experiment.errors import UserError


def _print(text: str) -> None:
    """print(), quiet when the reader has gone away (``navstudy inspect F | head``)."""
    try:
        print(text, flush=True)
    except BrokenPipeError:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())


@contextmanager
def _progress(label: str) -> Iterator[Callable[[float, float], None] | None]:
    """A progress callback ``(t, limit)`` for long re-simulations: a tqdm bar of simulated seconds on stderr
    (made at the first call, when the limit is known; cleared at the end); None when stderr is not a terminal."""
    if not sys.stderr.isatty():
        yield None
        return
    bars: list[tqdm] = []

    def show(t: float, limit: float) -> None:
        if not bars:
            bars.append(tqdm(total=limit, desc=label, file=sys.stderr, leave=False, dynamic_ncols=True,
                             bar_format="{desc}: {n:5.1f} / {total:g} s simulated |{bar:20}| {elapsed}<{remaining}"))
        bars[0].update(t - bars[0].n)

    try:
        yield show
    finally:
        for bar in bars:
            bar.close()


def cmd_replay(args: argparse.Namespace) -> int:
    from experiment.replay import verify as replay

    src = Path(args.file)
    if args.verify and args.as_condition:
        raise UserError("--verify and --as-condition are different jobs: give one of them")
    if args.out and not args.as_condition:
        raise UserError("--out is the counterfactual trial file: it needs --as-condition C")
    if args.verify:
        log = replay.load_trial(src)
        with _progress(f"re-simulating {src.name}") as cb:
            result = replay.verify(log, progress=cb)
        _print(result.report())
        return 0 if result.identical else 1
    if args.as_condition:
        if not args.out:
            raise UserError("--as-condition needs --out NEW.mcap (the counterfactual trial file to write)")
        with _progress(f"counterfactual {args.as_condition}") as cb:
            result = replay.counterfactual(src, args.as_condition, args.out, progress=cb)
        _print(result.report())
        return 0
    from experiment.replay import player

    log = replay.load_trial(src)
    if log.salvaged or not log.complete:
        print(f"notice: {src} is {replay.status_line(log)}; replaying it as far as it goes", file=sys.stderr)
    wrote = []
    html_path = None
    if args.html or args.open or not args.gif:
        html_path = player.write_html(log, args.html, max_frames=args.max_frames)
        size = html_path.stat().st_size
        wrote.append(f"{html_path} ({size / 1e6:.2f} MB; a self-contained player: open it in a browser)")
    if args.gif:
        gif = player.write_gif(log, args.gif, frames=args.gif_frames)
        wrote.append(f"{gif} ({gif.stat().st_size / 1e6:.2f} MB animation)")
    for w in wrote:
        _print(f"wrote {w}")
    if args.open and html_path is not None and not webbrowser.open(html_path.resolve().as_uri()):
        print(f"could not start a browser; open {html_path} by hand", file=sys.stderr)
    return 0


def cmd_inspect(args: argparse.Namespace) -> int:
    from experiment.replay.inspect import format_inspection, inspect_json, inspect_trial

    info = inspect_trial(args.file)
    _print(inspect_json(info) if args.json else format_inspection(info))
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``replay`` and ``inspect`` to the ``navstudy`` parser."""
    p = sub.add_parser(
        "replay",
        help="watch a logged trial (HTML player), verify it re-simulates exactly, or re-run its input "
        "under another condition",
        description="Watch a logged trial (default: a self-contained HTML player), verify that it re-simulates "
        "bit for bit (--verify), or feed its operator input open loop to another condition (--as-condition). "
        "Salvaged (truncated) logs replay as far as they go.",
    )
    p.add_argument("file", metavar="FILE.mcap", help="a trial log")
    p.add_argument("--html", metavar="OUT", help="where to write the HTML player (default: FILE.html beside the log)")
    p.add_argument("--open", action="store_true", help="open the player in the web browser")
    p.add_argument("--gif", metavar="OUT", help="export a short animation (GIF; alone, only the GIF is written)")
    p.add_argument("--gif-frames", type=int, default=150, metavar="N",
                   help="frames of the GIF (at most 200; default 150)")
    p.add_argument("--max-frames", type=int, default=8000, metavar="N",
                   help="downsample the per-step data of the player to at most N frames (default 8000)")
    p.add_argument("--verify", action="store_true",
                   help="re-simulate from the logged protocol, condition, seed and input; compare every message "
                   "(exit status 1 on a difference)")
    p.add_argument("--as-condition", choices=list(CONDITIONS), metavar="C",
                   help=f"counterfactual: re-run the logged operator input under condition C ({', '.join(CONDITIONS)})")
    p.add_argument("--out", metavar="NEW.mcap", help="the counterfactual trial file (never overwritten)")
    p.set_defaults(func=cmd_replay)

    q = sub.add_parser("inspect", help="what a trial log holds: who, what, channels, metrics, salvage notes",
                       description="Summarise a trial log: participant pseudonym, scenario, condition, seed, "
                       "software version, duration, complete or salvaged, channels with message counts, metrics "
                       "(logged, or recomputed for a salvaged log) and the salvage notes.")
    q.add_argument("file", metavar="FILE.mcap", help="a trial log")
    q.add_argument("--json", action="store_true", help="print the summary as JSON")
    q.set_defaults(func=cmd_inspect)
