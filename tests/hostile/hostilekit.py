"""Builders of hostile inputs for the corpus: the ``navstudy`` command run in-process, the check of a
refusal, and damaged files made from small good ones (MCAP written with the mcap library itself, cut,
flipped or rewritten; TOML with one line changed). Nothing here is shipped data: every file is made in
the test's temporary folder.
"""

from __future__ import annotations

import json
import os
import re
import socket
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader
from mcap.records import ChunkIndex
from mcap.writer import CompressionType, Writer

from experiment.log import format as lf
from experiment.log.reader import read_trial
from experiment.log.writer import TrialWriter

REPO = Path(__file__).resolve().parents[2]
PROTOCOLS = REPO / "protocols"
# The small builders of the other test folders (a synthetic study; registry helpers), reused, not copied.
for _kit in (REPO / "tests" / "analysis", REPO / "tests" / "participants"):
    if str(_kit) not in sys.path:
        sys.path.insert(0, str(_kit))

# --------------------------------------------------------------------------------------------------
# running navstudy and judging its outcome


@dataclass
class Outcome:
    """What one ``navstudy`` command did: exit status, stdout, stderr."""

    argv: list[str]
    code: int
    out: str
    err: str

    @property
    def command(self) -> str:
        return self.argv[0] if self.argv else ""


def navstudy(capsys: pytest.CaptureFixture, *argv: str | os.PathLike) -> Outcome:
    """``navstudy ARGV`` in this process (``experiment.app.cli.main``). An exception escaping ``main`` is
    what a person would see as a traceback: it fails the test, saying so."""
    from experiment.app.cli import main

    args = [str(a) for a in argv]
    capsys.readouterr()
    try:
        code = main(args)
    except SystemExit as exc:  # argparse's usage errors
        code = exc.code if isinstance(exc.code, int) else 2
    except Exception as exc:
        raise AssertionError(f"navstudy {' '.join(args)} ended in a traceback: {type(exc).__name__}: {exc}") from exc
    captured = capsys.readouterr()
    return Outcome(args, int(code), captured.out, captured.err)


def refused(o: Outcome, *needles: str, code: int = 2) -> str:
    """Assert a refusal: exit ``code``, no traceback, ONE error message on stderr (``navstudy CMD: error:``,
    argparse's own for a usage error) that contains every needle. Returns the message."""
    assert o.code == code, f"exit {o.code}, expected {code}; stderr: {o.err!r}; stdout: {o.out[-500:]!r}"
    assert "Traceback" not in o.err and "Traceback" not in o.out, o.err
    assert o.err.count("error:") == 1, f"expected one error message, got: {o.err!r}"
    message = o.err[o.err.index(f"navstudy {o.command}") if f"navstudy {o.command}" in o.err else 0:]
    assert message.startswith(f"navstudy {o.command}"), o.err
    for needle in needles:
        assert needle in message, f"{needle!r} not in {message!r}"
    return message


def accepted(o: Outcome, *needles: str) -> str:
    """Assert a command that went on: exit 0, no traceback; every needle in stdout + stderr."""
    text = o.out + o.err
    assert o.code == 0, f"exit {o.code}; stderr: {o.err!r}"
    assert "Traceback" not in text
    for needle in needles:
        assert needle in text, f"{needle!r} not in {text[-2000:]!r}"
    return text


# --------------------------------------------------------------------------------------------------
# protocols


def short_protocol(scenario: str = "power_grid", seconds: float = 3.0) -> str:
    """A shipped protocol with its time limit set to ``seconds`` (a fast trial)."""
    text = (PROTOCOLS / f"{scenario}.toml").read_text()
    new, n = re.subn(r"(?m)^time_limit_s = [0-9.]+", f"time_limit_s = {seconds!r}", text)
    assert n == 1
    return new


def changed(text: str, old: str, new: str) -> str:
    """``text`` with the one line starting ``old`` replaced by ``new`` (``new`` None: removed)."""
    pattern = re.compile(rf"(?m)^{re.escape(old)}.*$")
    out, n = pattern.subn(new.replace("\\", "\\\\") if new is not None else "", text, count=1)
    assert n == 1, f"no line starting {old!r}"
    return out


# --------------------------------------------------------------------------------------------------
# MCAP


def chunk_indexes(path: Path) -> list[ChunkIndex]:
    with open(path, "rb") as f:
        return sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)


def messages_in_order(path: Path) -> tuple[dict[str, str], list[tuple[int, str, Any]]]:
    """(metadata, [(log time, topic, payload)] in log-time order) of a good trial file."""
    log = read_trial(path)
    msgs = sorted(((t, topic, p) for topic, ms in log.messages.items() for t, p in ms), key=lambda m: m[0])
    return dict(log.metadata), msgs


def rewrite(src: Path, out: Path, compression: str = "zstd") -> Path:
    """The same messages and metadata, written again by navstudy's writer (e.g. uncompressed)."""
    md, msgs = messages_in_order(src)
    with TrialWriter(out, md, compression=compression, fsync=False) as w:
        for t, topic, p in msgs:
            w.write(topic, t, p)
    return out


def raw_mcap(
    out: Path,
    metadata: dict[str, str] | None,
    messages: list[tuple[int, str, Any]],
    *,
    schemas: dict[str, tuple[str, dict]] | None = None,
    library: str = "another-program/1.0",
) -> Path:
    """An MCAP file written with the mcap library directly, as another program would: JSON messages
    (a payload may be bytes, written as they are), in the order given, with ``schemas`` (topic -> (name,
    JSON schema)) overriding navstudy's; ``metadata`` None: no navstudy.trial record."""
    table = {**lf.CHANNELS, **(schemas or {})}
    with open(out, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="", library=library)
        if metadata is not None:
            w.add_metadata(lf.METADATA_NAME, metadata)
        channels: dict[str, int] = {}
        for t, topic, payload in messages:
            if topic not in channels:
                name, schema = table.get(topic, ("other.Message", {"type": "object"}))
                sid = w.register_schema(name=name, encoding="jsonschema", data=json.dumps(schema).encode())
                channels[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
            data = payload if isinstance(payload, bytes) else json.dumps(payload).encode()
            w.add_message(channel_id=channels[topic], log_time=t, publish_time=t, data=data)
        w.finish()
    return out


def with_payloads(src: Path, out: Path, topic: str, change, *, after_ns: int = 0, metadata: dict | None = None) -> Path:
    """``src`` written again (by the mcap library) with ``change(payload)`` applied to every ``topic`` message
    from ``after_ns`` on (it may return bytes: written as they are)."""
    md, msgs = messages_in_order(src)
    msgs = [(t, tp, change(dict(p)) if tp == topic and t >= after_ns else p) for t, tp, p in msgs]
    return raw_mcap(out, {**md, **(metadata or {})}, msgs)


def flip(src: Path, out: Path, offset: int, mask: int = 0x04) -> Path:
    data = bytearray(src.read_bytes())
    data[offset] ^= mask
    out.write_bytes(bytes(data))
    return out


def cut(src: Path, out: Path, size: int) -> Path:
    out.write_bytes(src.read_bytes()[:size])
    return out


def digit_changed(src: Path, out: Path, chunk: ChunkIndex) -> Path:
    """One digit of a number inside an uncompressed chunk changed (the JSON stays valid)."""
    data = bytearray(src.read_bytes())
    start = chunk.chunk_start_offset
    m = re.search(rb'"x":-?\d+\.(\d)', bytes(data[start : start + chunk.chunk_length]))
    assert m is not None, "no number in the chunk"
    at = start + m.start(1)
    data[at] = ord("7") if data[at] != ord("7") else ord("3")
    out.write_bytes(bytes(data))
    return out


# --------------------------------------------------------------------------------------------------
# other


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
