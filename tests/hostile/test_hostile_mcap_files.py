"""Hostile trial files through ``navstudy inspect`` and ``navstudy replay`` (--verify, the player, the
counterfactual): empty, foreign, cut anywhere, bit flips in compressed and uncompressed chunks, wrong
schemas, NaN / infinity / strings / missing fields in payloads, out-of-order and reversed times, damaged
metadata. Every file is made here from one real 3 s trial. The outcome of each is stated exactly: refused
with one message naming the file and what is wrong, or read as far as it can be trusted and called what it
is (salvaged, damaged, incomplete) — never "complete" when it is not, never a traceback."""

from __future__ import annotations

import json
import random
import shutil

import pytest
from hostilekit import (
    accepted,
    chunk_indexes,
    cut,
    digit_changed,
    flip,
    messages_in_order,
    raw_mcap,
    refused,
    with_payloads,
)

from experiment.log import format as lf

CMD = lf.TOPIC_OPERATOR_COMMAND
ONE_S = 1_000_000_000


def _metadata_changed(key: str, value: str | None):
    def make(trial, plain, tmp):
        md, msgs = messages_in_order(trial)
        if value is None:
            del md[key]
        else:
            md[key] = value
        return raw_mcap(tmp / "md.mcap", md, msgs)

    return make


def _payloads(topic: str, change, after_ns: int = ONE_S):
    return lambda trial, plain, tmp: with_payloads(trial, tmp / "p.mcap", topic, change, after_ns=after_ns)


def _bytes(data: bytes):
    def make(trial, plain, tmp):
        (tmp / "x.mcap").write_bytes(data)
        return tmp / "x.mcap"

    return make


def _flip_chunk(which: int, *, plain: bool = False):
    def make(trial, plain_file, tmp):
        src = plain_file if plain else trial
        c = chunk_indexes(src)[which]
        return flip(src, tmp / "flip.mcap", c.chunk_start_offset + c.chunk_length // 2)

    return make


def _digit_in_plain_chunk(trial, plain, tmp):
    return digit_changed(plain, tmp / "digit.mcap", chunk_indexes(plain)[1])


def _foreign(trial, plain, tmp):  # another program's MCAP file: its own schemas, no navstudy metadata
    msgs = [(k * ONE_S // 10, "/imu", {"ax": k * 0.1, "ay": 0.0}) for k in range(50)]
    return raw_mcap(tmp / "imu.mcap", None, msgs, schemas={"/imu": ("sensor_msgs.Imu", {"type": "object"})})


def _foreign_topics(trial, plain, tmp):  # navstudy's metadata over another program's topics
    md, _ = messages_in_order(trial)
    return raw_mcap(tmp / "imu.mcap", md, [(k * ONE_S // 10, "/imu", {"ax": k}) for k in range(50)])


def _wrong_schema(trial, plain, tmp):
    md, msgs = messages_in_order(trial)
    return raw_mcap(tmp / "schema.mcap", md, msgs, schemas={CMD: ("geometry_msgs.Twist", {"type": "object"})})


def _shuffled(trial, plain, tmp):  # the messages written in a random order; their log times are intact
    md, msgs = messages_in_order(trial)
    random.Random(4).shuffle(msgs)
    return raw_mcap(tmp / "shuffled.mcap", md, msgs)


def _reversed_times(trial, plain, tmp):
    md, msgs = messages_in_order(trial)
    end = msgs[-1][0]
    return raw_mcap(tmp / "reversed.mcap", md, [(end - t, topic, p) for t, topic, p in msgs])


def _twice(trial, plain, tmp):
    md, msgs = messages_in_order(trial)
    return raw_mcap(tmp / "twice.mcap", md, [m for m in msgs for _ in (0, 1)])


def _partial(trial, plain, tmp):
    out = tmp / (trial.name + ".partial")
    shutil.copy(trial, out)
    return out


def _logged_protocol(change):
    def make(trial, plain, tmp):
        md, msgs = messages_in_order(trial)
        md["protocol_toml"] = change(md["protocol_toml"])  # the hash is left as it was logged
        return raw_mcap(tmp / "proto.mcap", md, msgs)

    return make


def _absurd_protocol(text: str) -> str:
    return text.replace("control_points = 12", "control_points = 100000000", 1)


# id -> (make, inspect outcome, verify outcome). An outcome is (kind, needles): refused (exit 2, one message),
# complete / salvaged / damaged / incomplete (inspect: exit 0 and that status), identical / prefix (verify:
# exit 0, all or the trustworthy prefix re-simulates) or different (verify: exit 1, the first difference named).
CASES = {
    "empty": (_bytes(b""), ("refused", ["empty file (0 bytes)"]), ("refused", ["empty file (0 bytes)"])),
    "text": (_bytes(b"participant,condition\nP01,N\n"), ("refused", ["not an MCAP file"]),
             ("refused", ["not an MCAP file"])),
    "random-bytes": (_bytes(bytes(random.Random(1).randrange(256) for _ in range(4096))),
                     ("refused", ["not an MCAP file"]), ("refused", ["not an MCAP file"])),
    "magic-only": (_bytes(b"\x89MCAP0\r\n"),
                   ("refused", ["cut off after 8 bytes"]), ("refused", ["cut off after 8 bytes"])),
    "magic-then-noise": (_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 8), ("refused", ["cut off after 2056 bytes"]),
                         ("refused", ["cut off after 2056 bytes"])),
    "foreign-mcap": (_foreign, ("refused", ["without navstudy trial metadata", "not a navstudy trial log"]),
                     ("refused", ["without navstudy trial metadata"])),
    "foreign-topics": (_foreign_topics, ("complete", ['"/imu"']), ("different", ["/scene message #0"])),
    "bit-flip-compressed-chunk": (
        _flip_chunk(1), ("damaged", ["chunk 2 of 4", "failed its CRC check", "whole up to t = 1.00 s"]),
        ("prefix", ["compared only the messages before t = 1.000 s"])),
    "bit-flip-uncompressed-chunk": (
        _flip_chunk(1, plain=True), ("damaged", ["chunk 2 of", "failed its CRC check"]),
        ("prefix", ["compared only the messages before t = 1.000 s"])),
    "digit-changed-uncompressed": (
        _digit_in_plain_chunk, ("damaged", ["chunk 2 of", "failed its CRC check"]),
        ("prefix", ["compared only the messages before"])),
    "bit-flip-last-chunk": (_flip_chunk(-1), ("damaged", ["chunk 4 of 4", "failed its CRC check"]),
                            ("prefix", ["compared only the messages before t = 3.000 s"])),
    "wrong-schema": (_wrong_schema, ("complete", ["has schema 'geometry_msgs.Twist', the log format says "
                                                  "'navstudy.OperatorCommand'"]), ("identical", [])),
    "nan-in-payload": (_payloads(CMD, lambda p: json.dumps({**p, "u_h": [float("nan"), 0.0]}).encode()),
                       ("damaged", ["could not be decoded as JSON and were dropped"]),
                       ("prefix", ["compared only the messages before t = 1.000 s"])),
    "inf-in-payload": (_payloads(lf.TOPIC_TRUTH_POSE, lambda p: json.dumps(
        {**p, "pose": {**p["pose"], "position": {"x": float("inf"), "y": 0.0, "z": 0.0}}}).encode()),
        ("damaged", ["on /truth/pose could not be decoded as JSON"]), ("prefix", ["compared only the messages"])),
    "strings-in-commands": (_payloads(CMD, lambda p: {**p, "u_h": ["left", "up"]}), ("complete", []),
                            ("refused", ["/operator/command message #19 at t = 1.000 s cannot be replayed: u_h must "
                                         "be two finite numbers, got ['left', 'up']"])),
    "huge-commands": (_payloads(CMD, lambda p: {**p, "u_h": [1e308, -1e308]}), ("complete", []),
                      ("refused", ["u_h [1e+308, -1e+308] is beyond any operator's command (at most 1000 m/s)"])),
    "commands-missing-fields": (_payloads(CMD, lambda p: {"device": "x"}),
                                ("complete", []), ("refused", ["cannot be replayed: it has no u_h field"])),
    "commands-not-objects": (_payloads(CMD, lambda p: [1, 2, 3]), ("complete", []),
                             ("refused", ["cannot be replayed: the message is a list, not an object"])),
    "ended-not-a-flag": (_payloads(CMD, lambda p: {**p, "ended": "yes"}), ("complete", []),
                         ("refused", ["ended must be true or false, got 'yes'"])),
    "messages-out-of-order-in-the-file": (_shuffled, ("complete", []), ("identical", [])),
    "times-reversed": (_reversed_times, ("complete", []), ("different", ["field log_time"])),
    "every-message-twice": (_twice, ("complete", []), ("different", ["message(s) differ"])),
    "partial": (_partial, ("incomplete", [".partial: the trial did not end normally"]),
                ("prefix", ["the log is .partial"])),
    "seed-not-a-number": (_metadata_changed("seed", "abc"), ("complete", []),
                          ("refused", ["the logged seed 'abc' is not an integer"])),
    "condition-unknown": (_metadata_changed("condition", "ZZ"), ("complete", []),
                          ("refused", ["the logged condition 'ZZ' is none of N, CG-N, CG-V, CG-H"])),
    "protocol-missing": (_metadata_changed("protocol_toml", None), ("refused", ["lacks protocol_toml"]),
                         ("refused", ["the navstudy.trial metadata lacks protocol_toml: cannot replay it"])),
    "protocol-not-toml": (_metadata_changed("protocol_toml", "garbage = = "), ("complete", []),
                          ("refused", ["the logged protocol cannot be used",
                                       "(logged protocol_toml): not valid TOML"])),
    "protocol-absurd-size": (_logged_protocol(_absurd_protocol),
                             ("complete", ["does not match the logged protocol_sha256"]),
                             ("refused", ["path.control_points: must be ≤ 100, got 100000000"])),
    "protocol-text-damaged": (_logged_protocol(lambda t: t.replace("control_points = 12", "control_points = 13", 1)),
                              ("complete", ["the logged protocol_toml does not match the logged protocol_sha256"]),
                              ("different", ["the logged protocol_toml does not match the logged protocol_sha256"])),
    "format-version-newer": (_metadata_changed("format_version", "99"),
                             ("complete", ["format_version '99', this reader knows '1'"]), ("identical", [])),
}


@pytest.fixture
def hostile_file(request, trial_file, plain_trial_file, tmp_path):
    make = CASES[request.param][0]
    return make(trial_file, plain_trial_file, tmp_path)


def _judge_inspect(o, kind, needles):
    if kind == "refused":
        refused(o, *needles)
        return
    accepted(o)
    info = json.loads(o.out)
    if kind == "damaged":  # salvaged because part of it failed a check (rather than being cut off)
        assert info["status"] == "salvaged" and info["status_detail"].startswith("damaged ("), info["status_detail"]
    else:
        assert info["status"] == kind, info["status_detail"]
    assert info["complete"] is (kind == "complete")
    text = json.dumps(info, ensure_ascii=False)
    for needle in needles:
        assert needle in text, f"{needle!r} not in the inspection: {info['notes']}"


@pytest.mark.parametrize("hostile_file", list(CASES), indirect=True)
def test_inspect(cli, request, hostile_file):
    kind, needles = CASES[request.node.callspec.params["hostile_file"]][1]
    _judge_inspect(cli("inspect", hostile_file, "--json"), kind, needles)


@pytest.mark.parametrize("hostile_file", list(CASES), indirect=True)
def test_replay_verify(cli, request, hostile_file):
    kind, needles = CASES[request.node.callspec.params["hostile_file"]][2]
    o = cli("replay", hostile_file, "--verify")
    if kind == "refused":
        refused(o, str(hostile_file), *needles)
        return
    if kind == "different":
        assert o.code == 1 and "Traceback" not in o.err, o.err
        assert f"{hostile_file.name}: DIFFERENT" in o.out
    else:
        accepted(o)
        first = o.out.splitlines()[0]
        prefix = "the salvaged prefix" if kind == "prefix" else ""
        assert first.startswith(f"{hostile_file.name}: identical — {prefix}"), first
        if kind == "identical":
            assert "salvaged" not in first
    for needle in needles:
        assert needle in o.out, o.out


# ------------------------------------------------------------------------------------------ cut anywhere

CUTS = ["in-the-header", "in-the-metadata", "before-the-first-chunk", "inside-the-first-chunk",
        "between-chunks", "inside-the-last-chunk", "after-the-data", "in-the-footer"]


def _cut_at(trial, where: str) -> int:
    idx = chunk_indexes(trial)
    last = idx[-1]
    data_end = last.chunk_start_offset + last.chunk_length + last.message_index_length
    size = trial.stat().st_size
    return {"in-the-header": 12, "in-the-metadata": 600, "before-the-first-chunk": idx[0].chunk_start_offset,
            "inside-the-first-chunk": idx[0].chunk_start_offset + idx[0].chunk_length // 2,
            "between-chunks": idx[2].chunk_start_offset, "inside-the-last-chunk": last.chunk_start_offset + 100,
            "after-the-data": data_end + 13, "in-the-footer": size - 5}[where]


@pytest.mark.parametrize("where", CUTS)
def test_a_file_cut_anywhere_is_salvaged_or_refused_never_complete(cli, trial_file, tmp_path, where):
    path = cut(trial_file, tmp_path / "cut.mcap", _cut_at(trial_file, where))
    o = cli("inspect", path, "--json")
    if where in ("in-the-header", "in-the-metadata"):
        refused(o, f"{path}: cut off after", "nothing to replay")
        refused(cli("replay", path, "--verify"), f"{path}: cut off after")
        return
    info = json.loads(accepted(o))
    assert info["status"] == "salvaged" and not info["complete"], info
    assert "salvaged (the file was cut off" in info["status_detail"]
    v = cli("replay", path, "--verify")
    accepted(v)
    assert v.out.startswith(f"{path.name}: identical — the salvaged prefix"), v.out


# --------------------------------------------------------------------------- the player and the counterfactual


@pytest.mark.parametrize(
    ("case", "needles"),
    [
        ("commands-missing-fields", ["/operator/command message #19 at t = 1.000 s does not fit its schema "
                                     "navstudy.OperatorCommand ($: 'u_h' is a required property)",
                                     "the player cannot show this log"]),
        ("commands-not-objects", ["/operator/command message #19", "is not of type 'object'"]),
    ],
)
def test_the_player_refuses_messages_of_the_wrong_shape(cli, trial_file, plain_trial_file, tmp_path, case, needles):
    src = CASES[case][0](trial_file, plain_trial_file, tmp_path)
    refused(cli("replay", src, "--html", tmp_path / "p.html"), str(src), *needles)
    assert not (tmp_path / "p.html").exists()


def test_the_player_shows_a_damaged_file_as_far_as_it_goes(cli, trial_file, tmp_path):
    src = _flip_chunk(1)(trial_file, None, tmp_path)
    o = accepted(cli("replay", src, "--html", tmp_path / "p.html"), "replaying it as far as it goes")
    assert "damaged (" in o and (tmp_path / "p.html").stat().st_size > 0


@pytest.mark.parametrize("case", ["strings-in-commands", "huge-commands", "commands-missing-fields"])
def test_a_counterfactual_of_unusable_commands_is_refused_and_writes_nothing(cli, trial_file, tmp_path, case):
    src = CASES[case][0](trial_file, None, tmp_path)
    out = tmp_path / "cf.mcap"
    refused(cli("replay", src, "--as-condition", "N", "--out", out), "cannot be replayed")
    assert not out.exists() and not (tmp_path / "cf.mcap.partial").exists()


@pytest.mark.parametrize(
    ("make", "needles"),
    [
        (lambda tmp: tmp, ["is a directory, not a trial log"]),
        (lambda tmp: tmp / "nosuch.mcap", ["no trial log"]),
    ],
    ids=["a-folder", "missing"],
)
def test_a_path_that_is_no_file_is_refused(cli, tmp_path, make, needles):
    path = make(tmp_path)
    refused(cli("inspect", path), *needles)
    refused(cli("replay", path, "--verify"), *needles)


def test_a_missing_file_whose_partial_exists_names_the_partial(cli, trial_file, tmp_path):
    shutil.copy(trial_file, tmp_path / "t.mcap.partial")
    refused(cli("inspect", tmp_path / "t.mcap"), f"{tmp_path / 't.mcap.partial'} exists (a trial that did not finish)")
