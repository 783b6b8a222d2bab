"""MCAP trial logs: round trip, no overwriting, .partial handling, on-demand flush, salvage of killed
and truncated files, clear errors for non-MCAP files, determinism, size per minute."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.records import Chunk
from mcap.stream_reader import StreamReader, breakup_chunk

from experiment.log import format as lf
from experiment.log.format import partial_path
from experiment.log.reader import CorruptLogError, read_trial, salvage
from experiment.log.writer import EXISTS_MESSAGE, PARTIAL_EXISTS_MESSAGE, TrialWriter

STEP_NS = 20_000_000  # 50 Hz


def metadata(**over) -> dict[str, str]:
    md = lf.trial_metadata(
        pseudonym="P03",
        scenario="power_grid",
        condition="CG-V",
        seed=7,
        attempt=1,
        operator="simulated:greedy",
        protocol_toml="[scenario.power_grid]\ntime_limit_s = 90.0\n",
        software_version="0.1.0",
        time_limit_s=90.0,
        wall_clock_start="2024-05-01T09:30:00.000000Z",
    )
    md.update(over)
    return md


def step_messages(k: int, rng: np.random.Generator) -> list[tuple[str, dict]]:
    """The per-step topics of control step k (deterministic given the generator state)."""
    t = k * STEP_NS
    s = 2 * math.pi * k / 500
    x, y, th = 2 * math.cos(s), 2 * math.sin(s), s + math.pi / 2
    A = rng.normal(size=(3, 3)) * 0.1
    P = A @ A.T + 0.01 * np.eye(3)
    return [
        ("/truth/pose", lf.pose_in_frame(t, x, y, th)),
        ("/estimate/pose", lf.pose_in_frame(t, x + rng.normal() * 0.05, y + rng.normal() * 0.05, th)),
        ("/estimate/covariance", lf.covariance(P, float(np.linalg.eigvalsh(np.linalg.inv(P))[0]))),
        ("/operator/command", lf.operator_command(rng.normal(size=2) * 0.1, "simulated:greedy")),
        (
            "/controller/state",
            lf.controller_state(
                s=t / 1e9,
                usr=rng.normal(size=2),
                usr_desired=rng.normal(size=2),
                feedback=rng.normal(size=2),
                feedback_mode="arrow",
                schatten_norm=float(rng.uniform(1, 100)),
                v=0.5,
                omega=float(rng.normal()),
                loop_length=10.0,
            ),
        ),
    ]


OUTCOME = {
    "completed": True,
    "completion_time_s": 4.98,
    "time_limit_s": 90.0,
    "completion_time_normalized": 4.98 / 90.0,
    "lambda_min_info_mean": 12.5,
    "switches_activated": 1,
    "tiles_real": 0,
    "tiles_estimated": 0,
    "tile_difference": 0,
    "estimation_error_mean_m": 0.05,
    "path_length_m": 12.3,
    "operator_effort": 0.4,
    "ended_by": "completed",
    "extra_metric": [1.5, 2.5],
}


def write_trial(path: Path, steps: int = 250, seed: int = 0, md: dict | None = None, **kw) -> dict:
    """Write a small trial; return what was written: topic -> [(t, payload)]."""
    rng = np.random.default_rng(seed)
    written: dict[str, list] = {}

    def put(w, topic, t, payload):
        w.write(topic, t, payload)
        written.setdefault(topic, []).append((t, payload))

    with TrialWriter(path, md or metadata(), validate=True, **kw) as w:
        for k in range(steps):
            t = k * STEP_NS
            for topic, payload in step_messages(k, rng):
                put(w, topic, t, payload)
            if k % 10 == 0:
                put(w, "/path", t, lf.path([(0, 0), (1, 0), (1, 1)], [(0.5 * i, 0.25 * i) for i in range(6)]))
            if k == 100:
                put(w, "/task/events", t, lf.task_event("switch_activated", 0, "real", 1.0, 1.0))
                put(w, "/events", t, lf.log_message(t, "INFO", "switch 0 activated", "trial"))
                w.event_flush()
        put(w, "/trial/outcome", (steps - 1) * STEP_NS, OUTCOME)
    return written


@pytest.fixture(scope="module")
def good_file(tmp_path_factory) -> tuple[Path, dict]:
    path = tmp_path_factory.mktemp("good") / "P03_power_grid_CG-V_1.mcap"
    written = write_trial(path)
    return path, written


# -- round trip --------------------------------------------------------------------------------------


def test_round_trip(good_file):
    path, written = good_file
    assert path.exists() and not partial_path(path).exists()
    log = read_trial(path)
    assert log.complete and not log.salvaged, log.notes
    assert log.notes == []
    assert log.metadata == metadata()
    assert set(log.messages) == set(written)
    for topic, msgs in written.items():
        assert log.messages[topic] == msgs, topic  # log times and payloads, in order
    assert log.schemas["/truth/pose"] == "foxglove.PoseInFrame"
    assert log.schemas["/estimate/covariance"] == "navstudy.Covariance"
    assert log.last_log_time_ns == 249 * STEP_NS


def test_mcap_records_follow_the_conventions(good_file):
    path, _ = good_file
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        header = reader.get_header()
        assert header.library.startswith("foxglove-sdk-python/")  # the writer; navstudy's version is in the metadata
        assert header.profile == lf.MCAP_PROFILE
        assert dict(next(iter(reader.iter_metadata())).metadata)["software_version"] == "0.1.0"
        for schema in summary.schemas.values():
            assert schema.encoding == "jsonschema"
            if schema.name.startswith("foxglove."):
                assert schema.data == lf.FOXGLOVE_SCHEMA_TEXT[schema.name]  # verbatim published text
        for ch in summary.channels.values():
            assert ch.message_encoding == "json"
            assert summary.schemas[ch.schema_id].name == lf.CHANNELS[ch.topic][0]
        seq: dict[int, int] = {}
        for _s, ch, msg in reader.iter_messages(log_time_order=False):
            assert msg.publish_time == msg.log_time
            assert msg.sequence == seq.get(ch.id, 1)  # the SDK numbers each channel's messages 1, 2, 3, ...
            seq[ch.id] = msg.sequence + 1
        # chunk boundaries: every chunk spans less than the flush interval of simulated time
        assert len(summary.chunk_indexes) >= 5
        for ci in summary.chunk_indexes:
            assert ci.message_end_time - ci.message_start_time < 1_000_000_000
            assert ci.compression == "zstd"


def test_the_mcap_library_reads_it_with_every_crc_checked(good_file):
    """The mcap library's own readers, indexed and streaming, with CRC checks: every message, in order."""
    path, written = good_file
    n = sum(len(v) for v in written.values())
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary.statistics.message_count == n
        assert all(ci.message_index_length > 0 for ci in summary.chunk_indexes)  # message indexes after each chunk
        got = [(ch.topic, msg.log_time, lf.decode(msg.data)) for _s, ch, msg in reader.iter_messages()]
    assert len(got) == n
    for topic, msgs in written.items():
        assert [(t, p) for tp, t, p in got if tp == topic] == msgs
    with open(path, "rb") as f:
        records = list(StreamReader(f, validate_crcs=True, emit_chunks=True).records)
    chunks = [r for r in records if isinstance(r, Chunk)]
    assert len(chunks) == len(summary.chunk_indexes) and all(c.uncompressed_crc != 0 for c in chunks)
    for c in chunks:  # each chunk's records pass its CRC
        assert list(breakup_chunk(c, validate_crc=True))


def test_bad_writes_are_refused(tmp_path):
    with TrialWriter(tmp_path / "t.mcap", metadata()) as w:
        w.write("/truth/pose", 100, lf.pose_in_frame(100, 0, 0, 0))
        with pytest.raises(ValueError, match="went backwards"):
            w.write("/truth/pose", 99, lf.pose_in_frame(99, 0, 0, 0))
        with pytest.raises(ValueError, match="unknown topic '/nope'"):
            w.write("/nope", 200, {})
        with pytest.raises(ValueError, match="not JSON-serialisable"):
            w.write("/estimate/covariance", 200, {"P": [float("nan")] * 9, "lambda_min_info": 0.0})
    with pytest.raises(ValueError, match="missing keys: scenario"):
        TrialWriter(tmp_path / "u.mcap", {"pseudonym": "P1"})


# -- never overwrite; .partial -> final ------------------------------------------------------------------


def test_refuses_to_overwrite(tmp_path):
    final = tmp_path / "trial.mcap"
    final.write_bytes(b"precious")
    with pytest.raises(FileExistsError) as e:
        TrialWriter(final, metadata())
    assert str(e.value) == (
        f"{final} already exists: a trial file is never overwritten; re-run with a new attempt number"
    )
    assert str(e.value) == EXISTS_MESSAGE.format(path=final)
    assert final.read_bytes() == b"precious"

    other = tmp_path / "other.mcap"
    partial_path(other).write_bytes(b"half")
    with pytest.raises(FileExistsError) as e:
        TrialWriter(other, metadata())
    assert str(e.value) == (
        f"{other}.partial exists: an earlier run of this trial did not finish; keep it "
        "(read_trial salvages it) and re-run with a new attempt number"
    )
    assert str(e.value) == PARTIAL_EXISTS_MESSAGE.format(path=partial_path(other))
    assert partial_path(other).read_bytes() == b"half"


def test_partial_then_atomic_rename(tmp_path):
    final = tmp_path / "sub" / "trial.mcap"
    w = TrialWriter(final, metadata())
    w.write("/truth/pose", 0, lf.pose_in_frame(0, 0, 0, 0))
    assert partial_path(final).exists() and not final.exists()
    assert w.close() == final
    assert final.exists() and not partial_path(final).exists()
    assert read_trial(final).complete


def test_rename_never_replaces_a_file_that_appeared(tmp_path):
    final = tmp_path / "trial.mcap"
    w = TrialWriter(final, metadata())
    w.write("/truth/pose", 0, lf.pose_in_frame(0, 0, 0, 0))
    final.write_bytes(b"someone else's")
    with pytest.raises(FileExistsError, match="appeared while the trial was being written"):
        w.close()
    assert final.read_bytes() == b"someone else's"
    log = read_trial(partial_path(final))  # finished, readable, still .partial
    assert not log.salvaged and not log.complete and len(log.messages["/truth/pose"]) == 1


def test_exception_leaves_a_finished_readable_partial(tmp_path):
    final = tmp_path / "trial.mcap"
    with pytest.raises(RuntimeError, match="device unplugged"), TrialWriter(final, metadata()) as w:
        for k in range(60):
            w.write("/truth/pose", k * STEP_NS, lf.pose_in_frame(k * STEP_NS, k, 0, 0))
        raise RuntimeError("device unplugged")
    assert not final.exists()
    log = read_trial(partial_path(final))
    assert not log.salvaged, log.notes  # footer and summary were written
    assert not log.complete
    assert any(".partial" in n for n in log.notes)
    assert len(log.messages["/truth/pose"]) == 60
    ((t, fatal),) = log.messages["/events"]
    assert t == 59 * STEP_NS and fatal["level"] == 5
    assert fatal["message"] == "trial aborted: RuntimeError: device unplugged"
    assert log.metadata == metadata()


def test_missing_file_names_the_partial(tmp_path):
    final = tmp_path / "trial.mcap"
    partial_path(final).write_bytes(b"x")
    with pytest.raises(FileNotFoundError, match=r"trial\.mcap\.partial exists"):
        read_trial(final)


# -- on-demand flush -----------------------------------------------------------------------------------


def test_flush_closes_the_chunk_on_demand(tmp_path):
    final = tmp_path / "trial.mcap"
    w = TrialWriter(final, metadata(), flush_interval_ns=1_000_000_000)
    for k in range(10):  # 0 .. 180 ms: no automatic flush yet
        w.write("/truth/pose", k * STEP_NS, lf.pose_in_frame(k * STEP_NS, k, 0, 0))
    early = salvage(w.partial_path)
    assert early.metadata == metadata()  # metadata is on disk from the start
    assert early.message_count == 0  # the open chunk is invisible to a reader
    w.event_flush()
    assert w.flushes == 1
    assert len(salvage(w.partial_path).messages["/truth/pose"]) == 10
    # automatic: the first message >= 1 s after the last flush closes the chunk before it
    k = 10
    while w.flushes == 1:
        w.write("/truth/pose", k * STEP_NS, lf.pose_in_frame(k * STEP_NS, k, 0, 0))
        k += 1
    assert (k - 1) * STEP_NS - 9 * STEP_NS >= 1_000_000_000
    mid = salvage(w.partial_path)
    assert len(mid.messages["/truth/pose"]) == k - 1  # all but the one that triggered the flush
    w.close()


# -- kill -9 -----------------------------------------------------------------------------------------

CHILD = textwrap.dedent(
    """
    import sys, time
    from experiment.log import format as lf
    from experiment.log.writer import TrialWriter
    md = lf.trial_metadata(pseudonym="P09", scenario="power_grid", condition="N", seed=1, attempt=1,
                           operator="keyboard", protocol_toml="a = 1\\n", software_version="0.1.0",
                           time_limit_s=90.0)
    w = TrialWriter(sys.argv[1], md)
    print("ready", flush=True)
    t0 = time.monotonic()
    k = 0
    while True:  # 100 Hz, simulated time = wall time since start
        t = k * 10_000_000
        delay = t0 + t / 1e9 - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        w.write("/truth/pose", t, lf.pose_in_frame(t, k * 0.001, 0.0, 0.0))
        w.write("/operator/command", t, lf.operator_command([0.1, 0.0], "keyboard"))
        k += 1
        print(k, w.messages_on_disk, flush=True)  # how far the writer got, whatever the machine's load
    """
)


def test_kill_minus_9_writer_is_salvaged(tmp_path):
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    final = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, str(script), str(final)], stdout=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        assert proc.stdout.readline().strip() == "ready"
        t_start = time.monotonic()
        time.sleep(2.5)
        os.kill(proc.pid, signal.SIGKILL)
        killed_after = time.monotonic() - t_start
    finally:
        proc.wait(timeout=10)
    # the kill may cut the child's last line in half: only whole "k on_disk" lines count
    progress = [tuple(map(int, fields)) for fields in map(str.split, proc.stdout.read().splitlines())
                if len(fields) == 2]
    assert progress, "the writer wrote nothing in 2.5 s"
    steps_written, on_disk = progress[-1]
    assert proc.returncode == -signal.SIGKILL
    assert not final.exists()
    log = read_trial(partial_path(final))
    assert log.salvaged and not log.complete
    assert log.metadata["pseudonym"] == "P09" and log.metadata["operator"] == "keyboard"
    times = log.times("/truth/pose")
    assert times == [k * 10_000_000 for k in range(len(times))]  # a gap-free prefix
    covered_s = len(times) * 0.01  # 100 Hz
    lost_s = (steps_written - len(times)) * 0.01  # steps the writer had taken but the file lost
    print(f"\n[kill -9] killed after {killed_after:.2f} s at step {steps_written}; salvaged {len(times)} steps "
          f"= {covered_s:.2f} s; lost {lost_s:.2f} s")
    assert covered_s >= 1.0  # at least 1 s of messages
    assert 2 * len(times) >= on_disk  # everything the writer had flushed is read back (2 topics a step)
    # at no time during the run was more than 1 s (100 steps, + the one being written) not yet on disk
    assert max(k - d // 2 for k, d in progress) <= 101, max(k - d // 2 for k, d in progress)
    assert lost_s <= 1.05, (lost_s, log.notes)  # the flush interval is 1 s of log time
    assert log.times("/operator/command") == times
    assert any("last good log time" in n for n in log.notes)


# -- truncation, corruption, non-MCAP ------------------------------------------------------------------


def test_truncated_copies_salvage_a_prefix(good_file, tmp_path):
    path, written = good_file
    data = path.read_bytes()
    n = len(data)
    for cut in (9, 200, n // 5, n // 3, n // 2, 3 * n // 4, n - 40, n - 1):
        copy = tmp_path / f"cut_{cut}.mcap"
        copy.write_bytes(data[:cut])
        log = read_trial(copy)
        assert log.salvaged and not log.complete, cut
        assert log.notes[0].startswith("no footer"), log.notes
        for topic, msgs in log.messages.items():
            assert msgs == written[topic][: len(msgs)], (cut, topic)  # exactly a prefix
        if cut >= n - 40:  # only the summary is lost: every message is kept
            assert log.messages == written
        if cut > 1000:
            assert log.metadata == metadata()
        elif cut == 9:
            assert log.message_count == 0 and any("no navstudy.trial metadata" in x for x in log.notes)
        if 1000 < cut < n // 2:
            assert log.message_count < sum(map(len, written.values()))
            assert log.lost_bytes > 0
            assert any("unreadable" in x and "last good log time" in x for x in log.notes), log.notes


def test_damaged_chunk_is_skipped(good_file, tmp_path):
    path, written = good_file
    data = bytearray(path.read_bytes())
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    victim = chunks[2]
    mid = victim.chunk_start_offset + victim.chunk_length // 2
    data[mid : mid + 16] = b"\xff" * 16
    copy = tmp_path / "damaged.mcap"
    copy.write_bytes(bytes(data))
    log = read_trial(copy)
    assert log.salvaged and log.damaged and not log.complete
    assert log.damage[0].startswith(f"{copy}: chunk 3 of {len(chunks)} at byte {victim.chunk_start_offset} ")
    assert log.notes[0] == log.damage[0]
    total = sum(map(len, written.values()))
    assert 0 < log.message_count < total
    assert log.metadata == metadata()


@pytest.mark.parametrize(
    ("content", "what"),
    [
        (b"", "empty file"),
        (b"t,x,y\n0,1,2\n", "not an MCAP file"),
        (b"\x89MCA", "cut inside the MCAP magic"),
        (b"PK\x03\x04" + b"\x00" * 100, "not an MCAP file"),
    ],
)
def test_non_mcap_file_gives_corrupt_log_error(tmp_path, content, what):
    bad = tmp_path / "data.mcap"
    bad.write_bytes(content)
    for fn in (read_trial, salvage):
        with pytest.raises(CorruptLogError) as e:
            fn(bad)
        assert str(bad) in str(e.value) and what in str(e.value)
        assert e.value.path == bad


# -- determinism -------------------------------------------------------------------------------------


def _raw_messages(path: Path) -> list[tuple[str, int, bytes]]:
    with open(path, "rb") as f:
        return [(c.topic, m.log_time, m.data) for _s, c, m in make_reader(f).iter_messages()]


def test_same_messages_give_identical_bytes(tmp_path):
    a, b, c = tmp_path / "a.mcap", tmp_path / "b.mcap", tmp_path / "c.mcap"
    write_trial(a, steps=120)
    write_trial(b, steps=120)
    assert a.read_bytes() == b.read_bytes()  # same metadata too: the whole file is identical
    write_trial(c, steps=120, md=metadata(wall_clock_start="2025-01-01T00:00:00.000000Z"))
    assert _raw_messages(a) == _raw_messages(c)  # wall-clock metadata aside, identical messages


# -- size ---------------------------------------------------------------------------------------------


def synthetic_minute(path: Path, *, path_hz: int, full_scene_hz: int, dynamic_scene_hz: int) -> int:
    """One minute of a scenario-#2-like trial: per-step topics at 50 Hz (full-precision floats,
    noisy), /path with 12 control points and 60 samples, /scene with 4 markers, 100 tiles, the
    path strip, both robots and the arrow. Returns the file size in bytes."""
    rng = np.random.default_rng(1)
    tiles = [(-2.5 + 0.5 * (i % 10), -2.5 + 0.5 * (i // 10)) for i in range(100)]
    grey, green = lf.color(0.6, 0.6, 0.6, 0.4), lf.color(0.2, 0.8, 0.2, 0.6)
    with TrialWriter(path, metadata(), fsync=False) as w:
        for k in range(60 * 50):
            t = k * STEP_NS
            for topic, payload in step_messages(k, rng):
                w.write(topic, t, payload)
            ang = np.linspace(0, 2 * np.pi, 60, endpoint=False)
            samples = np.c_[2 * np.cos(ang) + rng.normal(size=60) * 0.01, 2 * np.sin(ang)]
            x, y = samples[k % 60]
            if path_hz and k % (50 // path_hz) == 0:
                w.write("/path", t, lf.path(samples[::5] * 1.1, samples))
            entities = []
            if full_scene_hz and k % (50 // full_scene_hz) == 0:
                entities += [
                    lf.scene_entity(
                        t,
                        "markers",
                        cylinders=[
                            lf.cylinder(mx, my, 0.1, 0.3, lf.color(1, 0.5, 0))
                            for mx, my in ((0, 2), (2, 0), (0, -2), (-2, 0))
                        ],
                    ),
                    lf.scene_entity(
                        t,
                        "tiles",
                        cubes=[
                            lf.cube(tx, ty, (0.45, 0.45, 0.01), green if (tx - x) ** 2 + (ty - y) ** 2 < 1 else grey)
                            for tx, ty in tiles
                        ],
                    ),
                ]
            if dynamic_scene_hz and k % (50 // dynamic_scene_hz) == 0:
                entities += [
                    lf.scene_entity(t, "path", lines=[lf.line(samples, lf.color(0, 0.4, 1), closed=True)]),
                    lf.scene_entity(t, "robot_estimated", arrows=[lf.arrow(x + 0.05, y, 1.0, 0.3, lf.color(0, 0, 1))]),
                    lf.scene_entity(t, "robot_real", arrows=[lf.arrow(x, y, 1.0, 0.3, lf.color(1, 0, 0, 0.5))]),
                    lf.scene_entity(
                        t, "feedback", arrows=[lf.arrow(x, y, float(rng.normal()), 0.4, lf.color(1, 1, 0))]
                    ),
                ]
            if entities:
                w.write("/scene", t, lf.scene_update(t, *entities))
    return path.stat().st_size


def test_bytes_per_minute(tmp_path, capsys):
    per_step = synthetic_minute(tmp_path / "s.mcap", path_hz=0, full_scene_hz=0, dynamic_scene_hz=0)
    brief = synthetic_minute(tmp_path / "a.mcap", path_hz=5, full_scene_hz=5, dynamic_scene_hz=5)
    proposed = synthetic_minute(tmp_path / "b.mcap", path_hz=1, full_scene_hz=1, dynamic_scene_hz=2)
    with capsys.disabled():
        print(f"\n[size] per-step topics at 50 Hz only: {per_step / 1e6:.3f} MB/min")
        print(f"[size] per-step 50 Hz + /path 5 Hz + /scene 5 Hz: {brief / 1e6:.3f} MB/min")
        print(f"[size] per-step 50 Hz + /path 1 Hz + /scene full 1 Hz, dynamic 2 Hz: {proposed / 1e6:.3f} MB/min")
    assert proposed <= 1_550_000
    assert brief < 2_200_000


def test_abort_before_any_message(tmp_path):
    w = TrialWriter(tmp_path / "t.mcap", metadata())
    assert w.abort("operator quit before the start") == w.partial_path
    log = read_trial(w.partial_path)
    assert not log.salvaged and log.metadata == metadata()
    assert log.payloads("/events")[0]["message"] == "trial aborted: operator quit before the start"


@pytest.mark.parametrize("options", [{"compression_level": 3}, {"compression": "lz4"}, {"compression": "none"}])
def test_compression_options_change_the_bytes_not_the_messages(tmp_path, options):
    written = write_trial(tmp_path / "a.mcap", steps=60)
    write_trial(tmp_path / "b.mcap", steps=60, **options)
    assert read_trial(tmp_path / "b.mcap").messages == read_trial(tmp_path / "a.mcap").messages
    assert read_trial(tmp_path / "a.mcap").messages == {t: m for t, m in written.items()}
    with open(tmp_path / "b.mcap", "rb") as f:
        kinds = {ci.compression for ci in make_reader(f, validate_crcs=True).get_summary().chunk_indexes}
    assert kinds == {{"none": ""}.get(options.get("compression"), options.get("compression", "zstd"))}
