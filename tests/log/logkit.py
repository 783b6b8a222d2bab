"""Small trial files for the reader tests, and the mcap library's own view of where their chunks are."""

from __future__ import annotations

import math
from pathlib import Path

from mcap.reader import make_reader
from mcap.records import ChunkIndex

from experiment.log import format as lf
from experiment.log.writer import TrialWriter

STEP_NS = 20_000_000  # 50 Hz


def metadata() -> dict[str, str]:
    return lf.trial_metadata(
        pseudonym="P05",
        scenario="power_grid",
        condition="CG-H",
        seed=3,
        attempt=1,
        operator="simulated:greedy",
        protocol_toml="[scenario]\nname = \"power_grid\"\n",
        software_version="0.1.0",
        time_limit_s=90.0,
        wall_clock_start="2024-05-01T09:30:00.000000Z",
    )


def write_trial(path: Path, steps: int = 260, compression: str = "zstd") -> dict[str, list[tuple[int, dict]]]:
    """A trial of ``steps`` control steps (chunks flushed every simulated second, and after the task event
    at step 120); returns what was written: topic -> [(log time, payload)]."""
    written: dict[str, list[tuple[int, dict]]] = {}

    def put(w: TrialWriter, topic: str, t: int, payload: dict) -> None:
        w.write(topic, t, payload)
        written.setdefault(topic, []).append((t, payload))

    with TrialWriter(path, metadata(), compression=compression, fsync=False, validate=True) as w:
        for k in range(steps):
            t, s = k * STEP_NS, 2 * math.pi * k / 250
            put(w, lf.TOPIC_TRUTH_POSE, t, lf.pose_in_frame(t, 2 * math.cos(s), 2 * math.sin(s), s + 1.5))
            put(w, lf.TOPIC_ESTIMATE_POSE, t, lf.pose_in_frame(t, 2 * math.cos(s) + 0.01 * k, 2 * math.sin(s), s))
            put(w, lf.TOPIC_COVARIANCE, t, lf.covariance([0.01 * (1 + k % 7)] * 9, 1.0 / (1 + k)))
            put(w, lf.TOPIC_OPERATOR_COMMAND, t, lf.operator_command([math.sin(s), math.cos(s)], "simulated:greedy"))
            if k == 120:
                put(w, lf.TOPIC_TASK_EVENTS, t, lf.task_event("switch_activated", 0, "real", 1.0, 1.0))
                w.event_flush()
    return written


def chunk_indexes(path: Path) -> list[ChunkIndex]:
    with open(path, "rb") as f:
        return sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)


def expected_without(written: dict[str, list[tuple[int, dict]]], chunk: ChunkIndex) -> dict[str, list]:
    """What is left when the messages of ``chunk`` (its log-time span: chunks never share a time) are lost."""
    keep = {
        topic: [(t, p) for t, p in msgs if not chunk.message_start_time <= t <= chunk.message_end_time]
        for topic, msgs in written.items()
    }
    return {topic: msgs for topic, msgs in keep.items() if msgs}


def flipped(path: Path, out: Path, offset: int, mask: int = 0x01) -> Path:
    data = bytearray(path.read_bytes())
    data[offset] ^= mask
    out.write_bytes(bytes(data))
    return out


def is_subsequence(part: list, whole: list) -> bool:
    it = iter(whole)
    return all(any(x == y for y in it) for x in part)
