"""What reading a trial file gives: :class:`TrialLog` (its messages, decoded, and what was wrong with the
file), or :class:`CorruptLogError` for a file that is no trial log at all. Read by
:mod:`experiment.log.reader`; a module of its own so that :mod:`experiment.log.metrics` can name the type
without importing the reader (which builds the metrics' columns)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path


class CorruptLogError(ValueError):
    """A trial log that cannot be read at all (empty, not MCAP, or nothing salvageable)."""

    def __init__(self, path: os.PathLike | str, problem: str):
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


@dataclass
class TrialLog:
    """One trial log, decoded.

    ``messages``: topic -> [(log_time_ns, payload dict), ...] in log-time order (file order among equal
    times).

    ``complete``: the whole file was read and nothing in it failed a check: it ends in its summary, footer
    and magic, every chunk passed its CRC check, every message was decoded, and it is not ``.partial``
    (the trial ended normally).

    ``salvaged``: only part of the file could be used — it was cut off (a killed writer, a truncated
    copy) or part of it is damaged — and ``messages`` holds what was kept: every message of every intact
    chunk. Such a log is never analysed as a whole trial.

    ``damage``: one line per damaged part, naming the file and the part (a chunk by its number, byte
    offset, log times and topics; a record; undecodable messages) and what was dropped. ``damaged`` is
    true when there is any; a damaged log is always ``salvaged`` and never ``complete``. A file that is
    merely cut off is salvaged but not damaged.

    ``notes``: everything odd or lost, for a person (the damage lines first).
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
    """Bytes of the file that could not be used (cut off, or in damaged parts)."""
    last_log_time_ns: int | None = None
    """The latest log time among the messages read (None if there are none)."""
    damage: list[str] = field(default_factory=list)
    gap_from_ns: int | None = None
    """The earliest log time at which messages were dropped inside the file (a damaged chunk's first log
    time, an undecodable message's): the messages before it are a gap-free prefix of what was written,
    the ones after it have a hole. None: nothing was dropped before the end of what was read (an intact
    file, or one that is only cut off). Replay and verification should use only the prefix."""
    indexed: bool = False
    """Read through the file's index (summary and chunk index): the file was whole. False: read record
    by record from the start (a cut or damaged file, or one whose index could not be used)."""

    @property
    def damaged(self) -> bool:
        return bool(self.damage)

    def payloads(self, topic: str) -> list[dict]:
        return [p for _, p in self.messages.get(topic, [])]

    def times(self, topic: str) -> list[int]:
        return [t for t, _ in self.messages.get(topic, [])]

    @property
    def message_count(self) -> int:
        return sum(len(v) for v in self.messages.values())
