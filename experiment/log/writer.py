"""Writing a trial log (one MCAP file per trial): ``TrialWriter``.

* never overwrites: refuses if the file or its ``.partial`` exists (``FileExistsError``);
* writes to ``NAME.mcap.partial``; on a normal ``close()`` writes the summary and footer, then renames to
  ``NAME.mcap`` atomically without ever replacing an existing file (``os.link`` + unlink; ``os.replace``
  after an existence check where hard links are not supported);
* if the ``with`` block raises, the file is finished (a ``foxglove.Log`` FATAL line naming the exception,
  summary, footer) but stays ``.partial``, so it is readable and visibly unfinished;
* channels and schemas are registered lazily from ``format.CHANNELS`` on a topic's first use;
* ``publish_time`` = ``log_time`` (simulated ns from trial start); ``log_time`` may not go backwards;
* the MCAP records are written by the Foxglove SDK's writer (``foxglove.open_mcap`` on the open
  ``.partial`` file, a ``foxglove.Context`` of its own per file, one ``foxglove.Channel`` per topic), whose
  per-message cost is a fraction of the pure-Python ``mcap`` writer's; sequence numbers are the SDK's
  (1, 2, 3, ... per channel) and the header's ``library`` is the SDK's (the navstudy version is in the
  ``navstudy.trial`` metadata);
* chunks (zstd by default) carry the CRC of their uncompressed records, which every read checks
  (:mod:`experiment.log.reader`); a chunk is built in memory and written whole (``disable_seeking``), so a
  killed writer leaves whole chunks and at most one cut-off record at the end. Chunks are closed and pushed
  to disk on demand: ``flush()`` finishes the chunk in progress with the SDK's ``MCAPWriter.flush()``
  ("finishes the current chunk (if any) and flushes the underlying writer"), then ``os.fsync``s the file.
  It runs automatically before the first message whose ``log_time`` is >= ``flush_interval_ns``
  (default 1 s of simulated time) after the previous flush, so all messages of one control step share a
  chunk, a chunk spans less than ``flush_interval_ns``, and a killed writer loses less than that. Call
  ``event_flush()`` after task events. A reader sees nothing of a chunk that is not closed: this is what
  makes a crash lose at most the last second.

Chunk boundaries depend only on simulated time, the messages and the calls to ``event_flush()``, so the
file is byte-reproducible (wall-clock metadata aside).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import foxglove
from foxglove.mcap import MCAPCompression, MCAPWriteOptions

from experiment.log import format as lf

__all__ = ["EXISTS_MESSAGE", "PARTIAL_EXISTS_MESSAGE", "TrialWriter"]

_COMPRESSION = {"zstd": MCAPCompression.Zstd, "lz4": MCAPCompression.Lz4, "none": None}

EXISTS_MESSAGE = "{path} already exists: a trial file is never overwritten; re-run with a new attempt number"
PARTIAL_EXISTS_MESSAGE = (
    "{path} exists: an earlier run of this trial did not finish; keep it (read_trial salvages it) "
    "and re-run with a new attempt number"
)


class TrialWriter:
    """Write one trial's MCAP log. Use as a context manager::

        with TrialWriter(path, metadata) as w:
            w.write("/truth/pose", t_ns, lf.pose_in_frame(t_ns, x, y, theta))
            ...

    ``metadata``: the ``navstudy.trial`` map (str -> str, all keys of ``log_format.METADATA_KEYS``;
    ``format_version`` is filled in if absent). ``flush_interval_ns``: simulated time between
    automatic chunk flushes. ``compression``: "zstd", "lz4" or "none"; ``compression_level``: zstd's level
    (1 by default: on these ~30 kB chunks as small as level 3 and faster, with tables small enough to stay
    out of the way of the control step's caches; 0 is the library default, 3). ``chunk_size``: a chunk is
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
        compression_level: int = 1,
        chunk_size: int = 1024 * 1024,
        fsync: bool = True,
        validate: bool = False,
        channels: Mapping[str, tuple[str, dict]] | None = None,
    ):
        self.path = Path(path)
        self.partial_path = lf.partial_path(self.path)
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

        options = MCAPWriteOptions(
            compression=_COMPRESSION[compression],
            profile=lf.MCAP_PROFILE,
            chunk_size=chunk_size,
            disable_seeking=True,  # chunks built in memory, written whole
            calculate_data_section_crc=False,  # chunks have their own CRC; this one only a full scan could check
            compression_level=compression_level,
            compression_threads=0,  # compress in this thread: deterministic bytes, no thread per file
        )
        self._context = foxglove.Context()  # this file's own: no other sink sees its channels
        self._schemas: dict[str, foxglove.Schema] = {}
        self._channels: dict[str, foxglove.Channel] = {}
        self._log: dict[str, Callable[[bytes, int], None]] = {}  # topic -> its channel's BaseChannel.log
        self._last_flush_ns: int | None = None
        self._last_log_time_ns: int | None = None
        self._unflushed = 0
        self.messages_written = 0
        self.flushes = 0
        self.closed = False
        self.finished_path: Path | None = None

        try:
            self._writer = foxglove.open_mcap(self._file, context=self._context, writer_options=options)
            self._writer.write_metadata(lf.METADATA_NAME, self.metadata)
            self._writer.flush()
            self._sync()
        except BaseException:
            self._file.close()
            raise

    # -- context manager ---------------------------------------------------------------------------

    def __enter__(self) -> TrialWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort(f"{exc_type.__name__}: {exc}")

    # -- writing -----------------------------------------------------------------------------------

    def _channel(self, topic: str) -> foxglove.Channel:
        channel = self._channels.get(topic)
        if channel is not None:
            return channel
        if topic not in self._channels_table:
            raise ValueError(f"unknown topic {topic!r}; the trial log has: {', '.join(self._channels_table)}")
        schema_name, schema = self._channels_table[topic]
        sdk_schema = self._schemas.get(schema_name)
        if sdk_schema is None:
            try:
                data = lf.schema_bytes(schema_name)
            except KeyError:
                data = lf.encode(schema)
            sdk_schema = foxglove.Schema(name=schema_name, encoding=lf.SCHEMA_ENCODING, data=data)
            self._schemas[schema_name] = sdk_schema
        channel = foxglove.Channel(topic, schema=sdk_schema, message_encoding=lf.MESSAGE_ENCODING,
                                   context=self._context)
        self._channels[topic] = channel
        # Channel.log(bytes) hands the bytes to Channel.base.log after type checks that cost as much again
        self._log[topic] = channel.base.log
        return channel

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
        log = self._log.get(topic)
        if log is None:
            self._channel(topic)
            log = self._log[topic]
        if self._last_flush_ns is None:
            self._last_flush_ns = t
        elif t - self._last_flush_ns >= self.flush_interval_ns:
            self.flush(at_ns=t)
        log(data, t)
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
            self._writer.flush()  # finish the open chunk, write it, flush the stream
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

    def _sync(self) -> None:
        self._file.flush()
        if self._fsync:
            os.fsync(self._file.fileno())

    # -- closing -----------------------------------------------------------------------------------

    def _finish(self) -> None:
        try:
            self._writer.close()  # summary and footer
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
                self._channel(lf.TOPIC_EVENTS).log(lf.encode(msg), log_time=t)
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


