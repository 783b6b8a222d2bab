"""The state hub: the newest state of each page, and the experimenter's bounded trial history.

The trial loop (one thread) publishes; the server's send loops (the event-loop thread) read. Only the
*latest* state is kept — publishing replaces it, a send loop that falls behind skips what it missed —
so nothing ever queues up. Each page's message is serialised once per change (:meth:`Latest.text`) and
shared by every connection.

The experimenter's λ_min(P⁻¹) curve and the two robots' traces are not "latest state": they are the
trial's history, sampled every ``History.every`` seconds of simulated time into an append-only list
(bounded by the trial's length). Each connection is sent the rows it has not had yet, so a page that
reconnects gets the whole curve again.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Sequence


class Latest:
    """A thread-safe, versioned latest value made of named parts (e.g. "flow" and "live")."""

    def __init__(self, **parts: object) -> None:
        self._lock = threading.Lock()
        self._parts: dict[str, object] = dict(parts)
        self._version = 0
        self._text: tuple[int, str] | None = None

    def set(self, name: str, value: object) -> None:
        """Replace one part (the old value is dropped)."""
        with self._lock:
            self._parts[name] = value
            self._version += 1

    def get(self, name: str) -> object:
        with self._lock:
            return self._parts.get(name)

    @property
    def version(self) -> int:
        return self._version

    def text(self) -> tuple[int, str]:
        """(version, JSON text of all parts), serialised once per version."""
        with self._lock:
            if self._text is None or self._text[0] != self._version:
                self._text = (self._version, json.dumps(self._parts, separators=(",", ":"), allow_nan=False))
            return self._text


class History:
    """Rows sampled every ``every`` s of simulated time; ``trial`` identifies the trial they belong to."""

    def __init__(self, columns: Sequence[str], every: float = 0.1) -> None:
        self.columns = tuple(columns)
        self.every = float(every)
        self._lock = threading.Lock()
        self._rows: list[list[float | None]] = []
        self._t_next = 0.0
        self.trial = 0

    def reset(self, trial: int) -> None:
        with self._lock:
            self._rows = []
            self._t_next = 0.0
            self.trial = trial

    def add(self, t: float, row: Sequence[float | None]) -> None:
        """Append ``row`` if ``t`` has reached the next sample time."""
        with self._lock:
            if t + 1e-9 >= self._t_next:
                self._rows.append(list(row))
                self._t_next = t + self.every

    def since(self, trial: int, n: int) -> tuple[int, int, list[list[float | None]]]:
        """(the current trial, the index of the first row returned, the rows): the rows after ``n`` if
        ``trial`` is the current one, all of them otherwise."""
        with self._lock:
            start = n if trial == self.trial else 0
            return self.trial, start, self._rows[start:]
