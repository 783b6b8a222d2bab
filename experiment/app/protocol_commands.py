"""``navstudy protocol``: check a protocol file and summarise it, or print the JSON Schema of the format.

``navstudy protocol FILE`` (a ``.toml`` file or a shipped scenario name) validates the file as a trial would
(:func:`experiment.protocol.load_protocol`; a bad file: one line per problem, exit status 2) and prints what
it sets up. ``navstudy protocol --schema`` prints the JSON Schema of the format
(:func:`experiment.protocol.protocol_json_schema`) for editors: e.g. Taplo / "Even Better TOML" with
``#:schema ./navstudy-protocol.schema.json`` as a file's first line, after
``navstudy protocol --schema > navstudy-protocol.schema.json``.
"""

from __future__ import annotations

import argparse
import json

from experiment.errors import UserError
from experiment.protocol import SCENARIOS, Protocol, load_protocol, protocol_json_schema

#: Keys that are another way of giving something (not a value with a default).
_ALTERNATIVES = frozenset({"infrastructure_monitoring.tile_centres"})


def defaults_used(protocol: Protocol) -> list[str]:
    """The keys the file leaves out (they take their documented default), as ``section.key``; a section left
    out altogether as ``[section]``. The other scenario's section is not listed."""
    config = protocol.config
    other = {s for s in SCENARIOS if s != protocol.scenario}
    out = []
    for name in type(config).model_fields:
        if name in other:
            continue
        section = getattr(config, name)
        if name not in config.model_fields_set:
            out.append(f"[{name}]")
            continue
        out += [f"{name}.{key}" for key in type(section).model_fields
                if key not in section.model_fields_set and f"{name}.{key}" not in _ALTERNATIVES]
    return out


def summary_lines(protocol: Protocol) -> list[str]:
    """What a protocol sets up, for people."""
    c = protocol.config
    kind, path, world, rates = protocol.kind, c.path, c.world, c.rates
    steps = round(protocol.time_limit * rates.control_hz)
    every = "every step" if rates.measurement_every == 1 else f"every {rates.measurement_every} steps"
    task = f"{path.user_task} ({path.point_ahead_s:g} s ahead)" if path.user_task == "point" else path.user_task
    defaults = defaults_used(protocol)
    return [
        f"{protocol.source}: a valid protocol (sha256 {protocol.sha256[:16]}…)",
        f"  scenario: {kind.name} (#{kind.number}, {kind.title}){f' — {protocol.title}' if protocol.title else ''}",
        f"  time limit: {protocol.time_limit:g} s; control at {rates.control_hz:g} Hz ({steps} steps), "
        f"a range reading {every}",
        f"  path: L_d {path.length:g} m, T {path.period_s:g} s, N {path.control_points} control points, "
        f"M {path.samples} samples; the operator moves the {task}",
        f"  sensor: 4 markers at d = {world.marker_distance:g} m, R = {world.measurement_variance:g} I, "
        f"D1 {world.weight_full_below:g} m, D2 {world.weight_zero_above:g} m",
        f"  layout: {protocol.task.describe()}",
        "  defaults used: " + (", ".join(defaults) if defaults else "none (every key is given)"),
    ]


def cmd_protocol(args: argparse.Namespace) -> int:
    if args.schema:
        print(json.dumps(protocol_json_schema(), indent=2, ensure_ascii=False))
        return 0
    if not args.file:
        raise UserError("give a protocol file (or a scenario name) to check, or --schema for the JSON Schema")
    for line in summary_lines(load_protocol(args.file)):  # a ProtocolError is a UserError: one line per problem
        print(line)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``protocol`` to the ``navstudy`` sub-commands."""
    p = sub.add_parser("protocol", help="check a protocol file and summarise it, or print the protocol JSON Schema",
                       description="Check a protocol file as a trial would (a bad file: one line per problem) and "
                                   "summarise what it sets up; or print the JSON Schema of the format for editors "
                                   "(navstudy protocol --schema > navstudy-protocol.schema.json).")
    p.add_argument("file", nargs="?", help="a protocol .toml file, or a shipped scenario name (power_grid, …)")
    p.add_argument("--schema", action="store_true", help="print the JSON Schema of protocol files (for editors)")
    p.set_defaults(func=cmd_protocol)
