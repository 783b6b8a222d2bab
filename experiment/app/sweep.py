"""Protocol variants for ``navstudy sweep``: ``--set KEY=V1,V2,…`` over protocol and operator parameters.

``KEY`` is a protocol key as written in the scenario's TOML file, ``section.key`` (``controller.mu``,
``world.marker_distance``, ``path.point_ahead_s`` …), applied to every scenario protocol of the study, or
``SCENARIO:section.key`` to change one scenario only; ``operator.NAME`` fixes a parameter of every
simulated participant (a field of :class:`experiment.operators.model.OperatorParams`, e.g.
``operator.attention``) instead of drawing it. Each value is a TOML value (``-10``, ``1.5``, ``true``,
``"text"``, ``[1.0, 2.0]``); commas inside brackets or quotes do not separate values. Several ``--set``
give every combination (their Cartesian product), in the order given.

A variant's protocol text is the original file with the keys rewritten by tomlkit (comments and layout
kept, so the text logged with each trial is readable), then checked by the protocol loader, whose message
names the key when a value is not allowed.
"""

from __future__ import annotations

import itertools
import tomllib
from dataclasses import dataclass, fields
from typing import Any

import tomlkit

from experiment.errors import UserError
from experiment.operators.model import OperatorParams
from experiment.protocol import parse_protocol

OPERATOR = "operator"


@dataclass(frozen=True)
class Setting:
    """One ``--set``: the scenario it is limited to (None: all), the key path and the values."""

    scenario: str | None
    path: tuple[str, ...]
    values: tuple[Any, ...]

    @property
    def key(self) -> str:
        return (f"{self.scenario}:" if self.scenario else "") + ".".join(self.path)


def split_values(text: str) -> list[str]:
    """``"-10,-50"`` → ``["-10", "-50"]``; commas inside ``[…]``, ``{…}`` or quotes are kept."""
    out, depth, quote, cur = [], 0, "", []
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    out.append("".join(cur).strip())
    return out


def toml_value(text: str, where: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        raise UserError(f"{where}: {text!r} is not a TOML value (a number, true/false, a \"quoted string\" or "
                        "[a, list])") from None


def parse_setting(text: str) -> Setting:
    """One ``--set KEY=V1,V2`` (module docstring)."""
    key, sep, rest = text.partition("=")
    key = key.strip()
    if not sep or not key or not rest.strip():
        raise UserError(f"--set {text!r}: expected KEY=VALUE[,VALUE…], e.g. controller.mu=-10,-50")
    scenario, colon, dotted = key.rpartition(":")
    path = tuple(p.strip() for p in (dotted if colon else key).split("."))
    if len(path) < 2 or not all(path):
        raise UserError(f"--set {text!r}: the key {key!r} must be section.key (e.g. controller.mu) or operator.NAME")
    if path[0] == OPERATOR:
        names = {f.name for f in fields(OperatorParams)}
        if len(path) != 2 or path[1] not in names:
            raise UserError(f"--set {text!r}: {'.'.join(path[1:])!r} is not an operator parameter; expected one of "
                            + ", ".join(sorted(names)))
    values = tuple(toml_value(v, f"--set {key}") for v in split_values(rest))
    return Setting(scenario.strip() or None, path, values)


@dataclass(frozen=True)
class Variant:
    """One combination of values: ``assignments`` ((Setting, value), …) and its label."""

    assignments: tuple[tuple[Setting, Any], ...]

    @property
    def label(self) -> str:
        return ", ".join(f"{s.key}={_show(v)}" for s, v in self.assignments) or "as in the protocols"

    @property
    def operator_overrides(self) -> tuple[tuple[str, Any], ...]:
        return tuple((s.path[1], v) for s, v in self.assignments if s.path[0] == OPERATOR)


def _show(v: Any) -> str:
    return tomlkit.item(v).as_string()


def variants(settings: list[Setting]) -> list[Variant]:
    """Every combination of the settings' values (Cartesian product, the first ``--set`` varying slowest)."""
    combos = itertools.product(*[[(s, v) for v in s.values] for s in settings])
    return [Variant(tuple(c)) for c in combos]


def apply_variant(scenarios: tuple[tuple[str, str], ...], variant: Variant) -> tuple[tuple[str, str], ...]:
    """The scenarios' protocol texts with the variant's protocol keys rewritten (and checked)."""
    known = {name for name, _ in scenarios}
    for s, _ in variant.assignments:
        if s.scenario and s.scenario not in known:
            raise UserError(f"--set {s.key}: no scenario {s.scenario!r} in the study; it has "
                            + ", ".join(sorted(known)))
    out = []
    for name, text in scenarios:
        doc = tomlkit.parse(text)
        for s, v in variant.assignments:
            if s.path[0] == OPERATOR or (s.scenario and s.scenario != name):
                continue
            _assign(doc, s, v, name)
        new = tomlkit.dumps(doc)
        parse_protocol(new, f"{name} protocol with {variant.label}")  # a ProtocolError names the key
        out.append((name, new))
    return tuple(out)


def _assign(doc: Any, s: Setting, value: Any, scenario: str) -> None:
    table = doc
    for part in s.path[:-1]:
        if part not in table:
            raise UserError(f"--set {s.key}: the {scenario} protocol has no [{'.'.join(s.path[:-1])}] table")
        table = table[part]
    table[s.path[-1]] = value
