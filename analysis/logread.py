"""Fast reading of the topics the analysis needs from a trial log (MCAP), as numpy-ready columns.

:func:`experiment.log.recording.read_trial` decodes every message of every topic through the ``mcap``
library's record classes and a heap merge; on a 400 s trial at 20 Hz (≈ 41 000 messages, with the
large ``/scene`` updates) that takes ≈ 2.4 s, so a study of 80 trials would take minutes. The
analysis needs only a few topics, so :func:`read_log` does this instead for a *finished* file (ends in
the MCAP footer and magic, name not ``.partial``):

* walks the records of the data section with ``struct`` (no per-record objects), decompresses each
  chunk once (zstd / lz4 / none; CRC checked when the writer stored one), and keeps the raw bytes of
  the messages of the wanted topics only;
* decodes the JSON of one topic in a single ``json.loads`` of ``[msg,msg,…]`` (one C-level parse
  instead of one Python call per message);
* orders each topic by log time (stable, as ``read_trial`` does).

Anything else — a ``.partial`` file, no footer, a damaged record, an unknown compression, a message
that is not JSON — falls back to :func:`experiment.log.recording.read_trial` (with its salvage and its
notes), so the contract of that function is kept: same metadata, same payloads in the same order,
same ``complete`` / ``salvaged`` flags. ``tests/analysis/test_trial_table.py`` holds the two readers
equal on the same files.
"""

from __future__ import annotations

import io
import json
import struct
import zlib
from collections.abc import Iterable
from pathlib import Path

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.records import Channel, Metadata

from experiment.log import format as lf
from experiment.log.metrics import METRIC_TOPICS, LogData, Topic, log_data
from experiment.log.recording import PARTIAL_SUFFIX, read_trial

#: The topics the trial table and the figures use: those the metrics are computed from.
ANALYSIS_TOPICS: tuple[str, ...] = METRIC_TOPICS

_MAGIC = b"\x89MCAP0\r\n"
_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x03, 0x04, 0x05, 0x06
_OP_FOOTER, _OP_METADATA, _OP_DATA_END = 0x02, 0x0C, 0x0F
_FOOTER_LEN = 1 + 8 + 8 + 8 + 4
_REC = struct.Struct("<BQ")
_CID = struct.Struct("<H")  # a message record starts with the channel id (u16), sequence (u32), log time (u64)
_U64 = struct.Struct("<Q")
_CHUNK = struct.Struct("<QQQI")  # start, end, uncompressed size, uncompressed crc


class _FallbackError(Exception):
    """The fast path does not handle this file; use read_trial."""


def read_log(path: str | Path, topics: Iterable[str] = ANALYSIS_TOPICS) -> LogData:
    """The ``topics`` of the trial log at ``path`` (see the module docstring).

    Raises what :func:`experiment.log.recording.read_trial` raises for a file that cannot be read at all
    (``FileNotFoundError``, ``experiment.log.recording.CorruptLogError``).
    """
    path = Path(path)
    wanted = frozenset(topics)
    if not path.name.endswith(PARTIAL_SUFFIX):
        try:
            return _read_fast(path, wanted)
        except Exception:  # _FallbackError or any surprise: the careful reader decides
            pass
    return _read_slow(path, wanted)


def _read_slow(path: Path, wanted: frozenset[str]) -> LogData:
    return log_data(read_trial(path), wanted)


def _string(buf: bytes | memoryview, off: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, off)
    return bytes(buf[off + 4 : off + 4 + n]).decode("utf-8"), off + 4 + n


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    if compression == "":
        return bytes(data)
    raise _FallbackError(f"compression {compression!r}")


def _read_fast(path: Path, wanted: frozenset[str]) -> LogData:
    data = path.read_bytes()
    n = len(data)
    if n < 2 * len(_MAGIC) + _FOOTER_LEN or data[:8] != _MAGIC or data[-8:] != _MAGIC:
        raise _FallbackError("no magic / footer")
    op, length = _REC.unpack_from(data, n - 8 - _FOOTER_LEN)
    if op != _OP_FOOTER or length != _FOOTER_LEN - 9:
        raise _FallbackError("no footer")
    channels: dict[int, tuple[str, str]] = {}  # id -> (topic, message encoding)
    raw: dict[int, tuple[list[int], list[memoryview]]] = {}  # wanted channel id -> (log times, JSON bytes)
    metadata: dict[str, str] | None = None
    view = memoryview(data)
    rec_at, cid_at, time_at = _REC.unpack_from, _CID.unpack_from, _U64.unpack_from

    def records(buf: memoryview, start: int, end: int, top: bool) -> bool:
        nonlocal metadata
        off = start
        while off < end:
            if end - off < 9:
                raise _FallbackError("record header cut off")
            opcode, length = rec_at(buf, off)
            body = off + 9
            off = body + length
            if off > end:
                raise _FallbackError("record cut off")
            if opcode == _OP_MESSAGE:  # the hot path: channel id, sequence, log time, publish time, data
                lists = raw.get(cid_at(buf, body)[0])
                if lists is not None:
                    lists[0].append(time_at(buf, body + 6)[0])
                    lists[1].append(buf[body + 22 : off])
                elif cid_at(buf, body)[0] not in channels:
                    raise _FallbackError("message before its channel")
            elif opcode == _OP_CHANNEL:
                ch = Channel.read(ReadDataStream(io.BytesIO(bytes(buf[body:off]))))
                channels[ch.id] = (ch.topic, ch.message_encoding)
                if ch.topic in wanted:
                    if ch.message_encoding != lf.MESSAGE_ENCODING:
                        raise _FallbackError("not JSON")
                    raw.setdefault(ch.id, ([], []))
            elif top and opcode == _OP_CHUNK:
                _s, _e, size, crc = _CHUNK.unpack_from(buf, body)
                compression, pos = _string(buf, body + _CHUNK.size)
                (rlen,) = time_at(buf, pos)
                payload = _decompress(compression, bytes(buf[pos + 8 : pos + 8 + rlen]), size)
                if len(payload) != size or (crc != 0 and zlib.crc32(payload) != crc):
                    raise _FallbackError("damaged chunk")
                records(memoryview(payload), 0, len(payload), False)
            elif top and opcode == _OP_METADATA:
                md = Metadata.read(ReadDataStream(io.BytesIO(bytes(buf[body:off]))))
                if md.name == lf.METADATA_NAME:
                    metadata = dict(md.metadata)
            elif top and opcode in (_OP_DATA_END, _OP_FOOTER):
                return True
        return False

    if not records(view, 8, n - 8, True):
        raise _FallbackError("no data end")
    topics: dict[str, Topic] = {}
    for cid, (times_list, datas) in raw.items():
        if not datas:
            continue
        name = channels[cid][0]
        if name in topics:
            raise _FallbackError("two channels for one topic")
        times = np.array(times_list, dtype=np.int64)
        payloads = json.loads(b"[" + b",".join(datas) + b"]")
        if len(payloads) != len(datas):  # a message holding "1,2" would split: let read_trial decide
            raise _FallbackError("message count")
        order = np.argsort(times, kind="stable")
        if np.any(order != np.arange(order.size)):
            times = times[order]
            payloads = [payloads[i] for i in order]
        topics[name] = Topic(times, payloads)
    notes: list[str] = []
    if metadata is None:
        notes.append(f"no {lf.METADATA_NAME} metadata record in the file")
    elif metadata.get("format_version") != lf.FORMAT_VERSION:
        notes.append(f"format_version {metadata.get('format_version')!r}, this reader knows {lf.FORMAT_VERSION!r}")
    return LogData(
        path=path,
        metadata=metadata or {},
        topics=topics,
        complete=True,
        salvaged=False,
        notes=notes,
        reader="fast",
    )
