"""Damaged trial files: every read checks the chunk CRCs (and the data-section CRC where there is one); a
damaged part is named (file, chunk number, byte offset, topics) and dropped, the rest is kept, and the log
is never taken for a whole trial. Cut files are salvaged up to the last whole record."""

from __future__ import annotations

import io
import re
from pathlib import Path

import logkit
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.records import ChunkIndex
from mcap.stream_reader import StreamReader
from mcap.writer import Writer

from experiment.log import format as lf
from experiment.log.metrics import METRIC_TOPICS
from experiment.log.reader import CorruptLogError, read_log, read_trial, salvage
from experiment.replay.inspect import inspect_trial


@pytest.fixture(scope="module", params=["none", "zstd"])
def trial(request, tmp_path_factory) -> tuple[Path, dict]:
    path = tmp_path_factory.mktemp(f"damage_{request.param}") / "P05_power_grid_CG-H_a1.mcap"
    return path, logkit.write_trial(path, compression=request.param)


def test_the_small_trial_is_whole_and_in_many_chunks(trial):
    path, written = trial
    log = read_trial(path)
    assert log.complete and not log.salvaged and not log.damaged and log.indexed, log.notes
    assert log.messages == written and log.notes == []
    assert len(logkit.chunk_indexes(path)) >= 5


def test_one_flipped_byte_in_a_chunk_is_named_and_only_that_chunk_is_dropped(trial, tmp_path):
    path, written = trial
    chunks = logkit.chunk_indexes(path)
    victim = chunks[3]
    bad = logkit.flipped(path, tmp_path / "bad.mcap", victim.chunk_start_offset + victim.chunk_length // 2)
    log = read_trial(bad)
    assert log.damaged and log.salvaged and not log.complete and not log.indexed
    assert log.messages == logkit.expected_without(written, victim)  # exactly the other chunks' messages
    (line,) = log.damage
    m = re.fullmatch(
        rf"{re.escape(str(bad))}: chunk 4 of {len(chunks)} at byte {victim.chunk_start_offset} "
        r"\(log time (\S+)–(\S+) s\) (failed its CRC check \(stored 0x\w+, computed 0x\w+\)|could not be read .*): "
        r"its (\d+) message\(s\) on (.*) were dropped",
        line,
    )
    assert m, line
    if victim.compression == "":  # an uncompressed chunk can only fail its CRC check
        assert m[3].startswith("failed its CRC check")
    assert float(m[1]) == victim.message_start_time / 1e9 and float(m[2]) == victim.message_end_time / 1e9
    lost = sum(len(v) for v in written.values()) - log.message_count
    assert int(m[4]) == lost and m[5].split(", ") == sorted(lf.PER_STEP_TOPICS[:4])
    assert log.notes[0] == line and log.notes[1].startswith("damaged: 1 of")
    assert log.lost_bytes >= victim.chunk_length
    assert log.gap_from_ns == victim.message_start_time  # what comes before it is a gap-free prefix
    assert salvage(bad).messages == log.messages


def test_a_damaged_file_is_not_analysed_or_inspected_as_whole(trial, tmp_path):
    path, written = trial
    victim = logkit.chunk_indexes(path)[1]
    bad = logkit.flipped(path, tmp_path / "bad.mcap", victim.chunk_start_offset + victim.chunk_length - 40)
    columns = read_log(bad)
    assert columns.salvaged and not columns.complete and columns.reader == "read_trial"
    assert str(bad) in columns.notes[0] and "chunk 2 of" in columns.notes[0]
    expected = logkit.expected_without(written, victim)
    for topic in METRIC_TOPICS:
        assert columns.topic(topic).payloads == [p for _, p in expected.get(topic, [])], topic
    info = inspect_trial(bad)
    assert info["status"] == "salvaged" and not info["complete"]
    assert any("chunk 2 of" in n for n in info["notes"])


def test_two_damaged_chunks_and_a_cut(trial, tmp_path):
    path, written = trial
    chunks = logkit.chunk_indexes(path)
    a, b, last = chunks[1], chunks[3], chunks[-1]
    once = logkit.flipped(path, tmp_path / "once.mcap", a.chunk_start_offset + a.chunk_length // 2, 0x80)
    twice = logkit.flipped(once, tmp_path / "twice.mcap", b.chunk_start_offset + b.chunk_length // 2, 0x10)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(twice.read_bytes()[: last.chunk_start_offset + 100])
    log = read_trial(cut)
    assert log.damaged and log.salvaged and not log.complete
    assert [re.match(r".*: chunk (\d+) of", d)[1] for d in log.damage] == ["2", "4"]
    assert "no footer at the end of the file" in log.notes[2]
    assert any(n.startswith(f"stopped at a record cut off at byte {last.chunk_start_offset}") for n in log.notes)
    kept = logkit.expected_without(logkit.expected_without(written, a), b)
    assert log.messages == {t: [m for m in v if m[0] < last.message_start_time] for t, v in kept.items()}
    assert log.gap_from_ns == a.message_start_time


def test_a_cut_file_is_salvaged_up_to_the_last_whole_chunk_and_is_not_damaged(trial, tmp_path):
    path, written = trial
    chunks = logkit.chunk_indexes(path)
    fourth = chunks[3]
    for where in (fourth.chunk_start_offset + fourth.chunk_length // 2, fourth.chunk_start_offset):
        cut = tmp_path / f"cut_{where}.mcap"
        cut.write_bytes(path.read_bytes()[:where])
        log = read_trial(cut)
        assert log.salvaged and not log.complete and not log.damaged and log.damage == []
        assert log.notes[0].startswith("no footer") and log.gap_from_ns is None
        end = chunks[2].message_end_time  # three whole chunks are kept
        assert log.messages == {t: [m for m in v if m[0] <= end] for t, v in written.items() if v[0][0] <= end}


def _first_record_at(path: Path, kind: type) -> int:
    stream = io.BytesIO(path.read_bytes())
    start = 8
    for record in StreamReader(stream, emit_chunks=True).records:
        if isinstance(record, kind):
            return start
        start = stream.tell()
    raise AssertionError(f"no {kind.__name__} in {path}")


def test_a_damaged_index_is_read_record_by_record_and_nothing_is_lost(trial, tmp_path):
    path, written = trial
    at = _first_record_at(path, ChunkIndex)
    bad = logkit.flipped(path, tmp_path / "index.mcap", at + 9 + 16 + 7, 0x40)  # chunk_start_offset's high byte
    log = read_trial(bad)
    assert log.complete and not log.salvaged and not log.damaged and not log.indexed
    assert log.messages == written
    assert log.notes[0].startswith("read record by record: the file's index could not be used"), log.notes


def test_a_chunk_hidden_behind_an_unknown_opcode_is_caught_by_the_statistics(trial, tmp_path):
    path, written = trial
    victim = logkit.chunk_indexes(path)[2]
    data = bytearray(path.read_bytes())
    data[victim.chunk_start_offset] = 0x99  # an opcode readers must skip: the chunk silently disappears
    bad = tmp_path / "skipped.mcap"
    bad.write_bytes(bytes(data))
    log = read_trial(bad)
    assert log.damaged and not log.complete
    assert "statistics count" in log.damage[0] and str(bad) in log.damage[0]
    assert log.gap_from_ns == 0  # the hole cannot be placed: no prefix is vouched for
    assert log.messages == logkit.expected_without(written, victim)


def _foreign_file(path: Path, messages: list[bytes]) -> Path:
    """A file written by the mcap library directly, with the data-section CRC on."""
    with open(path, "wb") as f:
        w = Writer(f, enable_data_crcs=True)
        w.start()
        w.add_metadata(lf.METADATA_NAME, logkit.metadata())
        sid = w.register_schema("foxglove.PoseInFrame", lf.SCHEMA_ENCODING, lf.schema_bytes("foxglove.PoseInFrame"))
        cid = w.register_channel(lf.TOPIC_TRUTH_POSE, lf.MESSAGE_ENCODING, sid)
        for k, data in enumerate(messages):
            w.add_message(cid, log_time=k, data=data, publish_time=k, sequence=k)
        w.finish()
    return path


def test_the_data_section_crc_is_checked_where_the_writer_stored_one(tmp_path):
    poses = [lf.encode(lf.pose_in_frame(k, k, 0, 0)) for k in range(3)]
    good = _foreign_file(tmp_path / "foreign.mcap", poses)
    log = read_trial(good)
    assert log.complete and not log.damaged and len(log.messages[lf.TOPIC_TRUTH_POSE]) == 3
    assert log.notes == ["read record by record: the data section has a CRC, which only a read of every record checks"]
    at = good.read_bytes().index(b"simulated:greedy")  # inside the metadata record, outside any chunk
    bad = logkit.flipped(good, tmp_path / "meta.mcap", at)
    log = read_trial(bad)
    assert log.damaged and not log.complete
    assert log.damage[0].startswith(f"{bad}: the data section failed its CRC check (stored 0x")
    assert len(log.messages[lf.TOPIC_TRUTH_POSE]) == 3 and log.gap_from_ns is None  # the chunks are intact


def test_undecodable_messages_are_damage(tmp_path):
    path = _foreign_file(tmp_path / "json.mcap", [b"{not json", lf.encode(lf.pose_in_frame(1, 1, 0, 0)), b"NaN"])
    log = read_trial(path)
    assert log.damaged and not log.complete
    assert log.damage == [f"{path}: 2 message(s) on /truth/pose could not be decoded as JSON and were dropped"]
    assert log.times(lf.TOPIC_TRUTH_POSE) == [1] and log.gap_from_ns == 0


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> tuple[Path, dict, Path]:
    d = tmp_path_factory.mktemp("tiny")
    path = d / "tiny.mcap"
    return path, logkit.write_trial(path, steps=130, compression="none"), d / "mutated.mcap"


def _check_trustworthy(path: Path, written: dict) -> None:
    """Whatever the damage: no exception but CorruptLogError; a complete log holds exactly what was written;
    anything else is salvaged, holds only written messages, in order, and before ``gap_from_ns`` exactly a
    prefix of them."""
    try:
        log = read_trial(path)
    except CorruptLogError:
        return
    if log.complete:
        assert not log.damaged and log.messages == written
        return
    assert log.salvaged or path.name.endswith(".partial")
    assert set(log.messages) <= set(written)
    for topic, msgs in log.messages.items():
        assert logkit.is_subsequence(msgs, written[topic]), topic
        before = [m for m in msgs if log.gap_from_ns is None or m[0] < log.gap_from_ns]
        assert before == written[topic][: len(before)], topic
    assert all(line.startswith(f"{path}: ") for line in log.damage)


@settings(max_examples=120, deadline=None, derandomize=True)
@given(where=st.floats(0, 1, exclude_max=True), bit=st.integers(0, 7))
def test_any_single_bit_flip_is_caught_or_harmless(tiny, where, bit):
    path, written, mutated = tiny
    data = bytearray(path.read_bytes())
    offset = int(where * len(data))
    data[offset] ^= 1 << bit
    mutated.write_bytes(bytes(data))
    if offset < 8:
        with pytest.raises(CorruptLogError):
            read_trial(mutated)
    _check_trustworthy(mutated, written)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(where=st.floats(0, 1, exclude_max=True))
def test_any_cut_keeps_a_prefix(tiny, where):
    path, written, mutated = tiny
    data = path.read_bytes()
    mutated.write_bytes(data[: max(8, int(where * len(data)))])
    log = read_trial(mutated)
    assert log.salvaged and not log.complete and not log.damaged, log.notes
    for topic, msgs in log.messages.items():
        assert msgs == written[topic][: len(msgs)], topic
