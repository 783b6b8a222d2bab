"""Reading trial logs: navstudy's one MCAP reader, built on the ``mcap`` library's readers.

``read_trial(path, topics=None) -> TrialLog``
    A whole file (it ends in the MCAP magic) is read through its index: ``mcap.reader.make_reader`` gives
    the summary (chunk index, statistics, metadata index); each chunk is read at its offset and broken up
    with its CRC checked (``breakup_chunk(validate_crc=True)``), and the messages must number what the
    statistics say. Anything else — no magic at the end (a killed writer, a truncated copy), a chunk that
    fails its CRC check or cannot be read, an index that does not match the data, a data-section CRC
    (checked only record by record) — and the file is read record by record from the start, as
    ``salvage`` does. ``topics``: decode only these topics' messages (every chunk is still checked).

``salvage(path) -> TrialLog``
    ``mcap.stream_reader.StreamReader`` reads the records in file order up to the last whole record, and
    checks the data-section CRC where the writer stored one (``validate_crcs``). Each chunk is broken up
    on its own with its CRC checked, so a damaged chunk costs only its own messages: the log keeps every
    message of every intact chunk and says, in ``damage`` and ``notes``, which chunk failed (its number,
    byte offset, log times and topics, from the message index records that follow it) and what was cut
    off. A file that ends in the magic is whole, so a record that cannot be read there is damage; in a
    file that does not, it is where the file was cut.

``read_log(path, topics=ANALYSIS_TOPICS) -> LogData``
    ``read_trial`` of the topics the analysis uses, as the columns :mod:`experiment.log.metrics` takes.

A file that is empty or not MCAP raises ``CorruptLogError`` naming the file; a missing file
``FileNotFoundError`` (naming the ``.partial`` if that exists instead). Payloads are decoded with
``format.decode``; a message that cannot be decoded is dropped and counted as damage.
"""

from __future__ import annotations

import errno
import io
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from operator import attrgetter, itemgetter
from pathlib import Path
from typing import Any

from mcap.reader import make_reader
from mcap.records import (
    Channel,
    Chunk,
    DataEnd,
    McapRecord,
    Message,
    MessageIndex,
    Metadata,
    Schema,
    Statistics,
)
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk
from mcap.summary import Summary
from mcap.writer import MCAP0_MAGIC

from experiment.log import format as lf
from experiment.log.metrics import METRIC_TOPICS, LogData, log_data
from experiment.log.trial_log import CorruptLogError, TrialLog

__all__ = ["ANALYSIS_TOPICS", "CorruptLogError", "TrialLog", "read_log", "read_trial", "salvage"]

#: The topics the trial table and the figures use: those the metrics are computed from.
ANALYSIS_TOPICS: tuple[str, ...] = METRIC_TOPICS


# --------------------------------------------------------------------------------------------------
# Public readers
# --------------------------------------------------------------------------------------------------


def read_trial(path: os.PathLike | str, topics: Iterable[str] | None = None) -> TrialLog:
    """Read a trial log through its index, or record by record if it is cut, damaged or has no usable
    index (see the module docstring). ``topics``: decode only these (default: all)."""
    path = Path(path)
    data = _file_bytes(path)
    wanted = None if topics is None else frozenset(topics)
    if data.endswith(MCAP0_MAGIC) and len(data) > len(MCAP0_MAGIC):
        try:
            log = _read_indexed(path, data, wanted)
        except _IndexUnusableError as e:
            log = _walk(path, data, wanted)
            if not log.damage:
                log.notes.insert(0, f"read record by record: {e}")
    else:
        log = _walk(path, data, wanted)
        log.notes.insert(0, "no footer at the end of the file (writer killed or file truncated): salvaged")
    if log.complete and path.name.endswith(lf.PARTIAL_SUFFIX):
        log.complete = False
        log.notes.insert(0, "file is .partial: the trial did not end normally (finished after an error)")
    return _settle(log)


def salvage(path: os.PathLike | str) -> TrialLog:
    """Read a killed, truncated or damaged trial log record by record; keep every intact chunk. ``damage``
    and ``notes`` say what was lost; ``lost_bytes`` and ``last_log_time_ns`` quantify it."""
    path = Path(path)
    log = _walk(path, _file_bytes(path), None)
    log.complete, log.salvaged = False, True
    return _settle(log)


def read_log(path: os.PathLike | str, topics: Iterable[str] = ANALYSIS_TOPICS) -> LogData:
    """The ``topics`` of the trial log at ``path`` as columns (``read_trial`` of those topics).

    ``reader`` is ``"fast"`` for a finished trial read whole through its index (``complete``) and
    ``"read_trial"`` for any other (a ``.partial``, or read record by record: cut, damaged, no usable
    index). Raises what ``read_trial`` raises.
    """
    wanted = tuple(topics)
    log = read_trial(path, wanted)
    columns = log_data(log, wanted)
    columns.reader = "fast" if log.indexed and log.complete else "read_trial"
    return columns


# --------------------------------------------------------------------------------------------------
# The file, its magic, the decoded messages
# --------------------------------------------------------------------------------------------------


def _file_bytes(path: Path) -> bytes:
    if not path.exists():
        alt = lf.partial_path(path)
        hint = f"; {alt} exists (a trial that did not finish): read that" if alt.exists() else ""
        raise FileNotFoundError(errno.ENOENT, f"no trial log {path}{hint}", str(path))
    data = path.read_bytes()
    magic = MCAP0_MAGIC
    if not data:
        raise CorruptLogError(path, "empty file (0 bytes): not a trial log, nothing to salvage")
    if len(data) < len(magic):
        if magic.startswith(data):
            raise CorruptLogError(path, f"only {len(data)} bytes, cut inside the MCAP magic: the writer died at once")
        raise CorruptLogError(path, f"not an MCAP file ({len(data)} bytes, no MCAP magic)")
    if not data.startswith(magic):
        raise CorruptLogError(path, f"not an MCAP file: it starts with {data[:8]!r}, not the MCAP magic {magic!r}")
    return data


class _Messages:
    """The schemas, channels and (undecoded) messages of the wanted topics, from records in file order."""

    def __init__(self, wanted: frozenset[str] | None):
        self.wanted = wanted
        self.schemas: dict[int, str] = {}
        self.channels: dict[int, Channel] = {}
        self.raw: dict[int, list[tuple[int, bytes]]] = {}  # wanted channel id -> [(log time, JSON bytes)]
        self.count = 0  # messages seen, every topic
        self.orphans = 0  # messages of a channel not (yet) defined
        self.first_orphan_ns: int | None = None

    def add(self, records: Iterable[McapRecord]) -> None:
        for rec in records:
            kind = type(rec)
            if kind is Message:
                self.count += 1
                raw = self.raw.get(rec.channel_id)
                if raw is not None:
                    raw.append((rec.log_time, rec.data))
                elif rec.channel_id not in self.channels:
                    self.orphans += 1
                    self.first_orphan_ns = _earliest(self.first_orphan_ns, rec.log_time)
            elif kind is Channel and rec.id not in self.channels:
                self.channels[rec.id] = rec
                if self.wanted is None or rec.topic in self.wanted:
                    self.raw[rec.id] = []
            elif kind is Schema:
                self.schemas.setdefault(rec.id, rec.name)


def _earliest(a: int | None, b: int | None) -> int | None:
    return b if a is None else a if b is None else min(a, b)


def _decode(raw: list[tuple[int, bytes]]) -> tuple[list[tuple[int, Any]], list[int]]:
    """The decoded messages, and the log times of those that could not be decoded."""
    decode = lf.decode
    try:
        return [(t, decode(d)) for t, d in raw], []
    except ValueError:
        pass
    out, dropped = [], []
    for t, d in raw:
        try:
            out.append((t, decode(d)))
        except ValueError:
            dropped.append(t)
    return out, dropped


def _assemble(path: Path, acc: _Messages, metadata: dict[str, str] | None, **flags: bool) -> TrialLog:
    """The TrialLog of what ``acc`` collected: decoded, in log-time order, with the contract's notes."""
    log = TrialLog(path=path, metadata=metadata or {}, messages={}, **flags)
    bad: dict[str, int] = {}
    for cid, raw in acc.raw.items():
        channel = acc.channels[cid]
        msgs, dropped = _decode(raw) if channel.message_encoding == lf.MESSAGE_ENCODING else ([], [t for t, _ in raw])
        if dropped:
            bad[channel.topic] = bad.get(channel.topic, 0) + len(dropped)
            log.gap_from_ns = _earliest(log.gap_from_ns, min(dropped))
        if msgs:
            log.messages.setdefault(channel.topic, []).extend(msgs)
            log.schemas.setdefault(channel.topic, acc.schemas.get(channel.schema_id, ""))
    for msgs in log.messages.values():
        msgs.sort(key=itemgetter(0))  # stable: equal times keep their file order
    log.last_log_time_ns = max((m[-1][0] for m in log.messages.values()), default=None)
    log.damage.extend(
        f"{path}: {n} message(s) on {topic} could not be decoded as JSON and were dropped" for topic, n in bad.items()
    )
    if acc.orphans:
        log.damage.append(f"{path}: {acc.orphans} message(s) of a channel the file does not define were dropped")
        log.gap_from_ns = _earliest(log.gap_from_ns, acc.first_orphan_ns)
    log.notes.extend(_contract_notes(log, metadata is not None))
    return log


def _contract_notes(log: TrialLog, metadata_seen: bool) -> list[str]:
    notes = []
    if not metadata_seen:
        notes.append(f"no {lf.METADATA_NAME} metadata record in the file")
    elif log.metadata.get("format_version") != lf.FORMAT_VERSION:
        notes.append(f"format_version {log.metadata.get('format_version')!r}, this reader knows {lf.FORMAT_VERSION!r}")
    for topic, name in log.schemas.items():
        expected = lf.CHANNELS.get(topic, (None,))[0]
        if expected is not None and expected != name:
            notes.append(f"{topic} has schema {name!r}, the log format says {expected!r}")
    return notes


def _trial_metadata(records: Iterable[Metadata]) -> dict[str, str] | None:
    found = None
    for md in records:
        if md.name == lf.METADATA_NAME:
            found = dict(md.metadata)
    return found


def _settle(log: TrialLog) -> TrialLog:
    """A damaged log is salvaged, never complete; its damage lines come first in the notes."""
    if log.damage:
        log.complete, log.salvaged = False, True
        log.notes[:0] = log.damage
    return log


# --------------------------------------------------------------------------------------------------
# A whole file, through its index
# --------------------------------------------------------------------------------------------------


class _IndexUnusableError(Exception):
    """The file's index cannot be used or does not match the data: read it record by record."""


def _read_indexed(path: Path, data: bytes, wanted: frozenset[str] | None) -> TrialLog:
    stream = io.BytesIO(data)
    try:
        reader = make_reader(stream)
        summary = reader.get_summary()
        if summary is None or not summary.chunk_indexes:
            raise _IndexUnusableError("the file has no chunk index")
        metadata = _trial_metadata(reader.iter_metadata())
        acc = _Messages(wanted)
        chunks = sorted(summary.chunk_indexes, key=attrgetter("chunk_start_offset"))
        for index in chunks:
            acc.add(breakup_chunk(_record_at(stream, index.chunk_start_offset, Chunk), validate_crc=True))
        last = chunks[-1]
        _check_index(stream, summary, acc, last.chunk_start_offset + last.chunk_length + last.message_index_length)
    except _IndexUnusableError:
        raise
    except Exception as e:  # a damaged chunk or index, anything the library refuses: record by record
        raise _IndexUnusableError(f"the file's index could not be used ({type(e).__name__}: {e})") from e
    return _assemble(path, acc, metadata, complete=True, salvaged=False, indexed=True)


def _record_at(stream: io.BytesIO, offset: int, kind: type) -> Any:
    stream.seek(offset)
    record = next(StreamReader(stream, skip_magic=True, emit_chunks=True).records)
    if not isinstance(record, kind):
        found = type(record).__name__
        raise _IndexUnusableError(f"the index points at a {found} at byte {offset}, not a {kind.__name__}")
    return record


def _check_index(stream: io.BytesIO, summary: Summary, acc: _Messages, after_chunks: int) -> None:
    """The index matches the data: every message has its channel, the statistics count the messages read,
    and there is no data-section CRC (which only a read of every record can check)."""
    if acc.orphans:
        raise _IndexUnusableError(f"{acc.orphans} message(s) come before their channel")
    stats = summary.statistics
    if stats is not None and stats.message_count != acc.count:
        raise _IndexUnusableError(f"the statistics count {stats.message_count} messages, the chunks hold {acc.count}")
    stream.seek(after_chunks)
    for record in StreamReader(stream, skip_magic=True, emit_chunks=True).records:
        if isinstance(record, DataEnd):
            if record.data_section_crc:
                raise _IndexUnusableError("the data section has a CRC, which only a read of every record checks")
            return
    raise _IndexUnusableError("no data end record after the last chunk")


# --------------------------------------------------------------------------------------------------
# Record by record: a cut, damaged or unindexed file
# --------------------------------------------------------------------------------------------------


@dataclass
class _BadChunk:
    number: int  # 1-based, in file order
    offset: int
    size: int
    start_ns: int
    end_ns: int
    problem: str
    channel_ids: set[int] = field(default_factory=set)
    messages: int = 0  # counted by its message index records


@dataclass
class _Walk:
    acc: _Messages
    size: int
    ends_whole: bool  # the file ends in the MCAP magic: it is not cut, so what cannot be read is damaged
    end: int = len(MCAP0_MAGIC)  # byte offset after the last record read
    metadata: dict[str, str] | None = None
    chunks: int = 0
    good_chunks: int = 0
    bad: list[_BadChunk] = field(default_factory=list)
    stop: Exception | None = None  # what ended the walk before the footer and magic
    stop_at: int | None = None  # the byte where that record starts
    data_crc: CRCValidationError | None = None
    statistics: Statistics | None = None
    whole: bool = False  # read to the footer and the closing magic


def _walk(path: Path, data: bytes, wanted: frozenset[str] | None) -> TrialLog:
    stream = io.BytesIO(data)
    w = _Walk(_Messages(wanted), len(data), data.endswith(MCAP0_MAGIC) and len(data) > len(MCAP0_MAGIC))
    records: Iterator[McapRecord] | None = _records(stream, w.size, skip_magic=False)
    while records is not None:
        records = _consume(records, stream, w)
    log = _assemble(path, w.acc, w.metadata, complete=w.whole, salvaged=not w.whole)
    _report(path, w, log)
    return log


def _records(stream: io.BytesIO, size: int, *, skip_magic: bool) -> Iterator[McapRecord]:
    return StreamReader(
        stream, skip_magic=skip_magic, emit_chunks=True, validate_crcs=True, record_size_limit=size
    ).records


def _consume(records: Iterator[McapRecord], stream: io.BytesIO, w: _Walk) -> Iterator[McapRecord] | None:
    """Take records until the end or a failure. A failed data-section CRC check is noted and the walk goes
    on after the data end record (the reader for the rest is returned)."""
    pending: _BadChunk | None = None
    try:
        for record in records:
            pending = _take(record, stream, w, pending)
            w.end = stream.tell()
    except CRCValidationError as e:
        if isinstance(e.record, DataEnd) and w.data_crc is None:
            w.data_crc, w.end = e, stream.tell()
            return _records(stream, w.size, skip_magic=True)
        w.stop = e
    except Exception as e:  # cut off, or a damaged record: what was read is kept
        w.stop = e
    else:
        w.whole = True
    if w.stop is not None and w.stop_at is None:
        w.stop_at = w.end
    return None


def _take(record: McapRecord, stream: io.BytesIO, w: _Walk, pending: _BadChunk | None) -> _BadChunk | None:
    """Use one top-level record; returns the damaged chunk whose message index records may follow."""
    kind = type(record)
    if kind is MessageIndex:
        if pending is not None:
            pending.channel_ids.add(record.channel_id)
            pending.messages += len(record.records)
        return pending
    if kind is Chunk:
        w.chunks += 1
        try:
            w.acc.add(breakup_chunk(record, validate_crc=True))
        except Exception as e:
            if not w.ends_whole and stream.tell() >= w.size:  # the last chunk of a cut file
                w.stop_at = w.end
                return None
            bad = _BadChunk(w.chunks, w.end, stream.tell() - w.end, record.message_start_time,
                            record.message_end_time, _chunk_problem(e))
            w.bad.append(bad)
            return bad
        w.good_chunks += 1
    elif kind is Metadata:
        if record.name == lf.METADATA_NAME:
            w.metadata = dict(record.metadata)
    elif kind is Statistics:
        w.statistics = record
    else:
        w.acc.add((record,))
    return None


def _chunk_problem(e: Exception) -> str:
    if isinstance(e, CRCValidationError):
        return f"failed its CRC check (stored {e.expected:#010x}, computed {e.actual:#010x})"
    return f"could not be read ({type(e).__name__}: {e})"


def _report(path: Path, w: _Walk, log: TrialLog) -> None:
    """Damage lines and notes: which chunks or records failed, what was cut off, what was kept."""
    topics = {cid: ch.topic for cid, ch in w.acc.channels.items()}
    log.damage.extend(_bad_chunk_line(path, b, w.chunks, topics) for b in w.bad)
    log.gap_from_ns = _earliest(log.gap_from_ns, min((b.start_ns for b in w.bad), default=None))
    if w.data_crc is not None:
        e = w.data_crc
        log.damage.append(f"{path}: the data section failed its CRC check (stored {e.expected:#010x}, computed "
                          f"{e.actual:#010x}): a record outside the chunks is damaged")
    unread = 0 if w.stop_at is None else w.size - w.stop_at
    stats = w.statistics
    if w.whole and not w.bad and stats is not None and stats.message_count != w.acc.count:
        log.damage.append(f"{path}: the file's statistics count {stats.message_count} messages, its records hold "
                          f"{w.acc.count}: a record is damaged (a chunk was skipped, or the statistics are wrong)")
        log.gap_from_ns = 0  # where the hole is cannot be told
    if w.stop is not None and w.ends_whole:
        log.damage.append(f"{path}: the record at byte {w.stop_at} could not be read ({type(w.stop).__name__}: "
                          f"{w.stop}); the remaining {unread} bytes of the file were not read")
    log.lost_bytes = unread + sum(b.size for b in w.bad)
    last = "none" if log.last_log_time_ns is None else f"{log.last_log_time_ns / 1e9:.3f} s"
    kept = f"kept {w.good_chunks} intact chunk(s), {log.message_count} message(s), last good log time {last}"
    if w.stop is not None and not w.ends_whole:
        if unread:
            log.notes.append(f"stopped at a record cut off at byte {w.stop_at}: {unread} bytes at the end of the "
                             f"file are unreadable; {kept}")
        else:
            log.notes.append(f"the file ends after {w.good_chunks} intact chunk(s) with no footer; {kept}")
    if log.damage:
        log.notes.append(f"damaged: {len(w.bad)} of {w.chunks} chunk(s) dropped, {log.lost_bytes} bytes unused; {kept}")


def _bad_chunk_line(path: Path, b: _BadChunk, chunks: int, topics: dict[int, str]) -> str:
    names = ", ".join(sorted({topics.get(c, f"channel {c}") for c in b.channel_ids}))
    what = f"its {b.messages} message(s) on {names} were dropped" if names else "its messages were dropped"
    return (f"{path}: chunk {b.number} of {chunks} at byte {b.offset} (log time {b.start_ns / 1e9:.3f}–"
            f"{b.end_ns / 1e9:.3f} s) {b.problem}: {what}")
