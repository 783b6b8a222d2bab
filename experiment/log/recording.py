"""Writing and reading trial logs (one MCAP file per trial).

Writing (``TrialWriter``)
    * never overwrites: refuses if the file or its ``.partial`` exists (``FileExistsError``);
    * writes to ``NAME.mcap.partial``; on a normal ``close()`` writes the summary and footer, then
      renames to ``NAME.mcap`` atomically without ever replacing an existing file (``os.link`` +
      unlink; ``os.replace`` after an existence check where hard links are not supported);
    * if the ``with`` block raises, the file is finished (a ``foxglove.Log`` FATAL line naming the
      exception, summary, footer) but stays ``.partial``, so it is readable and visibly unfinished;
    * channels and schemas are registered lazily from ``log_format.CHANNELS`` on a topic's first use;
    * ``publish_time`` = ``log_time`` (simulated ns from trial start); per-channel sequence numbers
      0, 1, 2, ...; ``log_time`` may not go backwards;
    * chunks (zstd) are closed and pushed to disk on demand: ``flush()`` finishes the chunk in
      progress, writes it, flushes the file object and ``os.fsync``s it. It runs automatically before
      the first message whose ``log_time`` is >= ``flush_interval_ns`` (default 1 s of simulated time)
      after the previous flush, so all messages of one control step share a chunk, a chunk spans less
      than ``flush_interval_ns``, and a killed writer loses less than that. Call ``event_flush()``
      after task events. The MCAP Python reader sees nothing of a chunk that is not closed: this is
      what makes a crash lose at most the last second.

      How: ``mcap.writer.Writer.flush()`` (public in the installed mcap 1.6: "finishes the chunk in
      progress, if any, writes everything buffered so far to the output stream, and flushes the
      stream"; it does not fsync) when it exists; with mcap versions that lack it, the writer's
      name-mangled private ``__finalize_chunk`` and ``__flush`` (``_Writer__finalize_chunk`` /
      ``_Writer__flush``), which is what ``flush()`` does.
      Chunk boundaries depend only on simulated time, the messages and the calls to
      ``event_flush()``, so the file is byte-reproducible (wall-clock metadata aside).

Reading (``read_trial``, ``salvage``)
    ``read_trial`` uses the normal ``mcap`` reader when the file ends in a footer and the MCAP magic;
    otherwise (a killed or truncated file), or when that reader fails, it falls back to ``salvage``,
    which parses the records sequentially, keeps every complete, intact chunk and says what was lost
    (unreadable bytes, the last good log time). A file that is empty or not MCAP at all raises
    ``CorruptLogError`` naming the file and the problem, never a raw library traceback.
"""

from __future__ import annotations

import errno
import io
import os
import struct
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, Writer

from experiment import __version__
from experiment.log import format as lf

__all__ = [
    "CorruptLogError",
    "TrialLog",
    "TrialWriter",
    "partial_path",
    "read_trial",
    "salvage",
]

MAGIC = b"\x89MCAP0\r\n"
PARTIAL_SUFFIX = ".partial"
_FOOTER_RECORD_LEN = 1 + 8 + 8 + 8 + 4  # opcode, length, summary_start, summary_offset_start, crc
_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}

EXISTS_MESSAGE = "{path} already exists: a trial file is never overwritten; re-run with a new attempt number"
PARTIAL_EXISTS_MESSAGE = (
    "{path} exists: an earlier run of this trial did not finish; keep it (read_trial salvages it) "
    "and re-run with a new attempt number"
)


class CorruptLogError(ValueError):
    """A trial log that cannot be read at all (empty, not MCAP, or nothing salvageable)."""

    def __init__(self, path: os.PathLike | str, problem: str):
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


def partial_path(path: os.PathLike | str) -> Path:
    """``NAME.mcap`` -> ``NAME.mcap.partial`` (where a trial is written until it closes normally)."""
    path = Path(path)
    return path.with_name(path.name + PARTIAL_SUFFIX)


# --------------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------------


class TrialWriter:
    """Write one trial's MCAP log. Use as a context manager::

        with TrialWriter(path, metadata) as w:
            w.write("/truth/pose", t_ns, lf.pose_in_frame(t_ns, x, y, theta))
            ...

    ``metadata``: the ``navstudy.trial`` map (str -> str, all keys of ``log_format.METADATA_KEYS``;
    ``format_version`` is filled in if absent). ``flush_interval_ns``: simulated time between
    automatic chunk flushes. ``compression``: "zstd", "lz4" or "none". ``chunk_size``: a chunk is
    also closed when its uncompressed size exceeds this many bytes. ``fsync``: ``os.fsync`` on every
    flush (turn off only for simulated, re-runnable studies: without it a killed process still loses
    nothing that was flushed, but a power cut may). ``validate``: check every payload against its
    schema (``log_format.validate``; for tests and development). ``channels``: the topic table,
    ``log_format.CHANNELS`` by default.
    """

    def __init__(
        self,
        path: os.PathLike | str,
        metadata: Mapping[str, str],
        *,
        flush_interval_ns: int = 1_000_000_000,
        compression: str = "zstd",
        chunk_size: int = 1024 * 1024,
        fsync: bool = True,
        validate: bool = False,
        channels: Mapping[str, tuple[str, dict]] | None = None,
    ):
        self.path = Path(path)
        self.partial_path = partial_path(self.path)
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of {', '.join(_COMPRESSION)}, got {compression!r}")
        if flush_interval_ns <= 0:
            raise ValueError(f"flush_interval_ns must be > 0, got {flush_interval_ns}")
        md = dict(metadata)
        md.setdefault("format_version", lf.FORMAT_VERSION)
        problems = lf.metadata_problems(md)
        if problems:
            raise ValueError(f"{self.path}: bad {lf.METADATA_NAME} metadata: " + "; ".join(problems))
        self.metadata = md
        self.flush_interval_ns = int(flush_interval_ns)
        self._fsync = fsync
        self._validate = validate
        self._channels_table = lf.CHANNELS if channels is None else channels

        if self.path.exists():
            raise FileExistsError(EXISTS_MESSAGE.format(path=self.path))
        if self.partial_path.exists():
            raise FileExistsError(PARTIAL_EXISTS_MESSAGE.format(path=self.partial_path))
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            # "x": exclusive creation, so two writers racing for the same trial cannot both win.
            self._file = open(self.partial_path, "xb")  # noqa: SIM115 (closed in close())
        except FileExistsError:
            raise FileExistsError(PARTIAL_EXISTS_MESSAGE.format(path=self.partial_path)) from None

        self._writer = Writer(
            self._file,
            chunk_size=chunk_size,
            compression=_COMPRESSION[compression],
        )
        self._schema_ids: dict[str, int] = {}
        self._channel_ids: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        self._last_flush_ns: int | None = None
        self._last_log_time_ns: int | None = None
        self._unflushed = 0
        self.messages_written = 0
        self.flushes = 0
        self.closed = False
        self.finished_path: Path | None = None

        self._writer.start(profile=lf.MCAP_PROFILE, library=f"navstudy/{__version__}")
        self._writer.add_metadata(lf.METADATA_NAME, self.metadata)
        self._sync()

    # -- context manager ---------------------------------------------------------------------------

    def __enter__(self) -> TrialWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort(f"{exc_type.__name__}: {exc}")

    # -- writing -----------------------------------------------------------------------------------

    def _channel(self, topic: str) -> int:
        cid = self._channel_ids.get(topic)
        if cid is not None:
            return cid
        if topic not in self._channels_table:
            raise ValueError(f"unknown topic {topic!r}; the trial log has: {', '.join(self._channels_table)}")
        schema_name, schema = self._channels_table[topic]
        sid = self._schema_ids.get(schema_name)
        if sid is None:
            try:
                data = lf.schema_bytes(schema_name)
            except KeyError:
                data = lf.encode(schema)
            sid = self._writer.register_schema(schema_name, lf.SCHEMA_ENCODING, data)
            self._schema_ids[schema_name] = sid
        cid = self._writer.register_channel(topic, lf.MESSAGE_ENCODING, sid)
        self._channel_ids[topic] = cid
        self._sequence[topic] = 0
        return cid

    def write(self, topic: str, log_time_ns: int, payload: Mapping[str, Any]) -> None:
        """Log ``payload`` on ``topic`` at simulated time ``log_time_ns`` (publish_time = log_time)."""
        if self.closed:
            raise ValueError(f"{self.partial_path}: write after close")
        t = int(log_time_ns)
        if t < 0:
            raise ValueError(f"{topic}: log_time_ns must be >= 0 (simulated ns from trial start), got {t}")
        if self._last_log_time_ns is not None and t < self._last_log_time_ns:
            raise ValueError(
                f"{topic}: log_time_ns went backwards ({t} after {self._last_log_time_ns}); "
                "messages must be written in simulated-time order"
            )
        if self._validate:
            lf.validate(topic, payload)
        try:
            data = lf.encode(payload)
        except (TypeError, ValueError) as e:
            raise ValueError(f"{topic} at t={t} ns: payload is not JSON-serialisable: {e}") from e
        cid = self._channel(topic)
        if self._last_flush_ns is None:
            self._last_flush_ns = t
        elif t - self._last_flush_ns >= self.flush_interval_ns:
            self.flush(at_ns=t)
        seq = self._sequence[topic]
        self._writer.add_message(cid, log_time=t, data=data, publish_time=t, sequence=seq)
        self._sequence[topic] = seq + 1
        self._last_log_time_ns = t
        self._unflushed += 1
        self.messages_written += 1

    def flush(self, at_ns: int | None = None) -> None:
        """Close the current chunk and force it out to disk (file flush + fsync).

        ``at_ns`` is the simulated time the next automatic flush is counted from (default: the last
        written log time).
        """
        if self.closed:
            return
        if self._unflushed:
            self._close_chunk()
            self._sync()
            self.flushes += 1
            self._unflushed = 0
        self._last_flush_ns = self._last_log_time_ns if at_ns is None else at_ns

    @property
    def messages_on_disk(self) -> int:
        """Messages written and flushed to disk: what a kill at this moment leaves readable."""
        return self.messages_written - self._unflushed

    def event_flush(self) -> None:
        """Flush now: call right after writing a task event, so it reaches the disk at once."""
        self.flush()

    def _close_chunk(self) -> None:
        public_flush = getattr(self._writer, "flush", None)
        if callable(public_flush):
            public_flush()
        else:  # mcap without Writer.flush(): the same two private steps it performs
            self._writer._Writer__finalize_chunk()  # type: ignore[attr-defined]
            self._writer._Writer__flush()  # type: ignore[attr-defined]

    def _sync(self) -> None:
        self._file.flush()
        if self._fsync:
            os.fsync(self._file.fileno())

    # -- closing -----------------------------------------------------------------------------------

    def _finish(self) -> None:
        try:
            self._writer.finish()
            self._sync()
        finally:
            self._file.close()
            self.closed = True

    def close(self) -> Path:
        """Normal end: write summary and footer, rename ``.partial`` -> final name. Returns the path."""
        if self.closed:
            if self.finished_path is None:
                raise ValueError(f"{self.partial_path}: already closed without finishing")
            return self.finished_path
        self._finish()
        _rename_no_clobber(self.partial_path, self.path)
        if self._fsync:  # make the rename itself durable
            fd = os.open(self.path.parent, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        self.finished_path = self.path
        return self.path

    def abort(self, reason: str = "aborted") -> Path:
        """Abnormal end: log ``reason`` (FATAL on /events), finish the file, but keep it ``.partial``."""
        if self.closed:
            return self.partial_path
        try:
            t = self._last_log_time_ns or 0
            if lf.TOPIC_EVENTS in self._channels_table:
                msg = lf.log_message(t, "FATAL", f"trial aborted: {reason}", "navstudy.recording")
                cid = self._channel(lf.TOPIC_EVENTS)
                seq = self._sequence[lf.TOPIC_EVENTS]
                self._writer.add_message(cid, log_time=t, data=lf.encode(msg), publish_time=t, sequence=seq)
                self._sequence[lf.TOPIC_EVENTS] = seq + 1
        except Exception:  # best effort: finishing the file matters more
            pass
        try:
            self._finish()
        except Exception:  # the file stays a salvageable .partial
            if not self._file.closed:
                self._file.close()
            self.closed = True
        self.finished_path = None
        return self.partial_path


def _rename_no_clobber(src: Path, dst: Path) -> None:
    """Rename ``src`` to ``dst`` atomically, raising FileExistsError rather than replacing ``dst``."""
    clash = f"{dst} appeared while the trial was being written; the finished log is kept as {src}"
    try:
        os.link(src, dst)  # atomic, and fails if dst exists
    except FileExistsError:
        raise FileExistsError(clash) from None
    except OSError:  # no hard links here (some network / FAT file systems)
        if dst.exists():
            raise FileExistsError(clash) from None
        os.replace(src, dst)
        return
    os.unlink(src)


# --------------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------------


@dataclass
class TrialLog:
    """One trial log, decoded.

    ``messages``: topic -> [(log_time_ns, payload dict), ...] in log-time order. ``complete``: the
    file has its summary and is not ``.partial`` (the trial ended normally). ``salvaged``: read by
    the sequential fallback (killed or truncated writer). ``notes``: what is odd or was lost.
    """

    path: Path
    metadata: dict[str, str]
    messages: dict[str, list[tuple[int, dict]]]
    complete: bool
    salvaged: bool
    notes: list[str] = field(default_factory=list)
    schemas: dict[str, str] = field(default_factory=dict)
    """topic -> schema name, as recorded in the file."""
    lost_bytes: int = 0
    """Bytes of the file that could not be read (salvage only)."""
    last_log_time_ns: int | None = None
    """The latest log time among the messages read (None if there are none)."""

    def payloads(self, topic: str) -> list[dict]:
        return [p for _, p in self.messages.get(topic, [])]

    def times(self, topic: str) -> list[int]:
        return [t for t, _ in self.messages.get(topic, [])]

    @property
    def message_count(self) -> int:
        return sum(len(v) for v in self.messages.values())


def read_trial(path: os.PathLike | str) -> TrialLog:
    """Read a trial log; falls back to ``salvage`` for a killed or truncated file.

    Raises ``FileNotFoundError`` if there is no such file (naming the ``.partial`` if that exists
    instead) and ``CorruptLogError`` if the file is empty or not MCAP.
    """
    path = Path(path)
    if not path.exists():
        alt = partial_path(path)
        hint = f"; {alt} exists (a trial that did not finish): read that" if alt.exists() else ""
        raise FileNotFoundError(errno.ENOENT, f"no trial log {path}{hint}", str(path))
    data = path.read_bytes()
    _check_magic(path, data)
    is_partial = path.name.endswith(PARTIAL_SUFFIX)
    if not _has_footer(data):
        log = _salvage_bytes(path, data)
        log.notes.insert(0, "no footer at the end of the file (writer killed or file truncated): salvaged")
        return log
    try:
        log = _read_indexed(path, data)
    except Exception as e:  # any library failure means: fall back to the record parser
        log = _salvage_bytes(path, data)
        log.notes.insert(0, f"the MCAP reader failed ({type(e).__name__}: {e}): salvaged")
        return log
    if is_partial:
        log.complete = False
        log.notes.insert(0, "file is .partial: the trial did not end normally (finished after an error)")
    return log


def salvage(path: os.PathLike | str) -> TrialLog:
    """Read a killed or truncated trial log record by record; keep everything up to the last intact
    chunk. ``notes`` say what was lost; ``lost_bytes`` and ``last_log_time_ns`` quantify it."""
    path = Path(path)
    data = path.read_bytes()
    _check_magic(path, data)
    return _salvage_bytes(path, data)


def _check_magic(path: Path, data: bytes) -> None:
    if not data:
        raise CorruptLogError(path, "empty file (0 bytes): not a trial log, nothing to salvage")
    if len(data) < len(MAGIC):
        if MAGIC.startswith(data):
            raise CorruptLogError(path, f"only {len(data)} bytes, cut inside the MCAP magic: the writer died at once")
        raise CorruptLogError(path, f"not an MCAP file ({len(data)} bytes, no MCAP magic)")
    if data[: len(MAGIC)] != MAGIC:
        raise CorruptLogError(path, f"not an MCAP file: it starts with {data[:8]!r}, not the MCAP magic {MAGIC!r}")


def _has_footer(data: bytes) -> bool:
    n = len(data)
    if n < 2 * len(MAGIC) + _FOOTER_RECORD_LEN or data[-len(MAGIC) :] != MAGIC:
        return False
    start = n - len(MAGIC) - _FOOTER_RECORD_LEN
    opcode, length = struct.unpack_from("<BQ", data, start)
    return opcode == Opcode.FOOTER and length == _FOOTER_RECORD_LEN - 9


def _decode_into(
    log: TrialLog, channel: Channel, message: Message, schema_names: Mapping[int, str], bad: dict[str, int]
) -> None:
    if channel.message_encoding != lf.MESSAGE_ENCODING:
        bad[channel.topic] = bad.get(channel.topic, 0) + 1
        return
    try:
        payload = lf.decode(message.data)
    except ValueError:
        bad[channel.topic] = bad.get(channel.topic, 0) + 1
        return
    log.messages.setdefault(channel.topic, []).append((message.log_time, payload))
    log.schemas.setdefault(channel.topic, schema_names.get(channel.schema_id, ""))
    if log.last_log_time_ns is None or message.log_time > log.last_log_time_ns:
        log.last_log_time_ns = message.log_time


def _finish_notes(log: TrialLog, bad: Mapping[str, int], metadata_seen: bool) -> None:
    for topic, n in bad.items():
        log.notes.append(f"{n} message(s) on {topic} could not be decoded as JSON and were skipped")
    if not metadata_seen:
        log.notes.append(f"no {lf.METADATA_NAME} metadata record in the file")
    elif log.metadata.get("format_version") != lf.FORMAT_VERSION:
        log.notes.append(
            f"format_version {log.metadata.get('format_version')!r}, this reader knows {lf.FORMAT_VERSION!r}"
        )
    for topic, name in log.schemas.items():
        expected = lf.CHANNELS.get(topic, (None,))[0]
        if expected is not None and expected != name:
            log.notes.append(f"{topic} has schema {name!r}, the log format says {expected!r}")
    for msgs in log.messages.values():
        msgs.sort(key=lambda m: m[0])  # stable: equal times keep their file order


def _read_indexed(path: Path, data: bytes) -> TrialLog:
    reader = make_reader(io.BytesIO(data))
    summary = reader.get_summary()
    if summary is None:
        raise ValueError("no summary section")
    log = TrialLog(path=path, metadata={}, messages={}, complete=True, salvaged=False)
    metadata_seen = False
    for md in reader.iter_metadata():
        if md.name == lf.METADATA_NAME:
            log.metadata = dict(md.metadata)
            metadata_seen = True
    names = {sid: s.name for sid, s in summary.schemas.items()}
    bad: dict[str, int] = {}
    for _schema, channel, message in reader.iter_messages(log_time_order=True):
        _decode_into(log, channel, message, names, bad)
    _finish_notes(log, bad, metadata_seen)
    return log


def _opname(opcode: int) -> str:
    try:
        return Opcode(opcode).name
    except ValueError:
        return f"opcode {opcode:#x}"


def _salvage_bytes(path: Path, data: bytes) -> TrialLog:
    log = TrialLog(path=path, metadata={}, messages={}, complete=False, salvaged=True)
    n = len(data)
    offset = len(MAGIC)
    schemas: dict[int, str] = {}
    channels: dict[int, Channel] = {}
    bad: dict[str, int] = {}
    metadata_seen = False
    chunks_ok = chunks_bad = 0
    skipped = 0
    stop_reason = ""
    footer_seen = False
    while offset < n:
        if n - offset < 9:
            stop_reason = f"a record header cut off at byte {offset}"
            break
        opcode, length = struct.unpack_from("<BQ", data, offset)
        body_start = offset + 9
        if length > n - body_start:
            stop_reason = f"a {_opname(opcode)} record cut off at byte {offset} ({n - body_start} of {length} bytes)"
            break
        body = data[body_start : body_start + length]
        stream = ReadDataStream(io.BytesIO(body))
        try:
            if opcode == Opcode.CHUNK:
                chunk = Chunk.read(stream)
                records = breakup_chunk(chunk, validate_crc=True)
                for rec in records:
                    if isinstance(rec, Schema):
                        schemas[rec.id] = rec.name
                    elif isinstance(rec, Channel):
                        channels[rec.id] = rec
                    elif isinstance(rec, Message):
                        ch = channels.get(rec.channel_id)
                        if ch is None:
                            bad[f"channel {rec.channel_id}"] = bad.get(f"channel {rec.channel_id}", 0) + 1
                        else:
                            _decode_into(log, ch, rec, schemas, bad)
                chunks_ok += 1
            elif opcode == Opcode.SCHEMA:
                rec = Schema.read(stream)
                schemas[rec.id] = rec.name
            elif opcode == Opcode.CHANNEL:
                rec = Channel.read(stream)
                channels[rec.id] = rec
            elif opcode == Opcode.MESSAGE:
                rec = Message.read(stream, length)
                ch = channels.get(rec.channel_id)
                if ch is not None:
                    _decode_into(log, ch, rec, schemas, bad)
            elif opcode == Opcode.METADATA:
                rec = Metadata.read(stream)
                if rec.name == lf.METADATA_NAME:
                    log.metadata = dict(rec.metadata)
                    metadata_seen = True
            elif opcode == Opcode.FOOTER:
                footer_seen = True
        except Exception as e:  # a damaged record: skip it, keep what is intact
            if opcode == Opcode.CHUNK:
                chunks_bad += 1
            skipped += 9 + length
            log.notes.append(
                f"{_opname(opcode)} record at byte {offset} is damaged ({type(e).__name__}: {e}); "
                f"its {9 + length} bytes were skipped"
            )
        offset = body_start + length
        if footer_seen:
            break
    unread = n - offset if not footer_seen else max(0, n - offset - len(MAGIC))
    log.lost_bytes = unread + skipped
    last = "none" if log.last_log_time_ns is None else f"{log.last_log_time_ns / 1e9:.3f} s"
    if stop_reason:
        log.notes.append(
            f"stopped at {stop_reason}: {unread} bytes at the end of the file are unreadable; "
            f"kept {chunks_ok} intact chunk(s), {log.message_count} message(s), last good log time {last}"
        )
    elif not footer_seen:
        log.notes.append(
            f"the file ends after {chunks_ok} intact chunk(s) with no footer; kept {log.message_count} "
            f"message(s), last good log time {last}"
        )
    if chunks_bad:
        log.notes.append(f"{chunks_bad} damaged chunk(s) were skipped")
    _finish_notes(log, bad, metadata_seen)
    return log
