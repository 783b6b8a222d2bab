"""Hostile trial files in a study's data folder, through ``navstudy report``: every damaged, foreign or
mislabelled file is left out and named in problems.csv with the reason, and the statistics use only the
trustworthy files — their numbers equal those of the intact study. One data folder holds all the damage
(the 16 files of P01 and P02, one kind each) and is reported once; P03–P05 stay intact."""

from __future__ import annotations

import contextlib
import io
import json
import random
import shutil
from pathlib import Path

import pandas as pd
import pytest
from hostilekit import accepted, chunk_indexes, digit_changed, flip, messages_in_order, raw_mcap, rewrite

from experiment.log import format as lf

CMD, COV, TRUTH = lf.TOPIC_OPERATOR_COMMAND, lf.TOPIC_COVARIANCE, lf.TOPIC_TRUTH_POSE


def _rewritten(path: Path, *, metadata: dict | None = None, topic: str | None = None, change=None, order=None) -> None:
    md, msgs = messages_in_order(path)
    md.update(metadata or {})
    if topic is not None:
        msgs = [(t, tp, change(dict(p)) if tp == topic else p) for t, tp, p in msgs]
    if order is not None:
        order(msgs)
    path.unlink()
    raw_mcap(path, md, msgs)


def _uncompressed_digit(path: Path) -> None:
    plain = rewrite(path, path.with_name("plain.tmp.mcap"), compression="none")
    digit_changed(plain, path, chunk_indexes(plain)[0])
    plain.unlink()


def _protocol_text_changed(path: Path) -> None:
    md, msgs = messages_in_order(path)
    md["protocol_toml"] = md["protocol_toml"].replace("activation_radius = 0.15", "activation_radius = 0.5")
    md["protocol_toml"] = md["protocol_toml"].replace("visit_radius = 0.2", "visit_radius = 0.9")
    path.unlink()
    raw_mcap(path, md, msgs)


# kind -> (damage(path), problems.csv kind, what its message says)
DAMAGE = {
    "bit-flip-compressed": (lambda p: flip(p, p, chunk_indexes(p)[0].chunk_start_offset + 200),
                            "salvaged", "failed its CRC check"),
    "digit-changed-uncompressed": (_uncompressed_digit, "salvaged", "failed its CRC check"),
    "cut-in-half": (lambda p: p.write_bytes(p.read_bytes()[: p.stat().st_size // 2]), "salvaged", "no footer"),
    "empty": (lambda p: p.write_bytes(b""), "unreadable", "empty file (0 bytes)"),
    "not-mcap": (lambda p: p.write_text("P01,N,3\n"), "unreadable", "not an MCAP file"),
    "foreign-mcap": (lambda p: (p.unlink(), raw_mcap(p, None, [(0, "/imu", {"ax": 1})])),
                     "metadata", "no navstudy.trial metadata"),
    "scenario-mislabelled": (lambda p: _rewritten(p, metadata={"scenario": "power_grid" if "monitoring" in str(p)
                                                               else "infrastructure_monitoring"}),
                             "metadata", "in the path but"),
    "condition-unknown": (lambda p: _rewritten(p, metadata={"condition": "ZZ"}), "metadata",
                          "but 'ZZ' in the metadata"),
    "participant-swapped": (lambda p: _rewritten(p, metadata={"pseudonym": "P04"}), "metadata",
                            "in the path but 'P04' in the metadata"),
    "format-newer": (lambda p: _rewritten(p, metadata={"format_version": "99"}), "metadata", "log format '99'"),
    "protocol-text-damaged": (_protocol_text_changed, "metadata", "does not match its logged SHA-256"),
    "strings-in-payload": (lambda p: _rewritten(p, topic=CMD, change=lambda m: {**m, "u_h": ["a", "b"]}),
                           "unreadable", "metrics could not be computed"),
    "field-missing": (lambda p: _rewritten(p, topic=TRUTH, change=lambda m: {"foo": 1}), "unreadable",
                      "a message has no field 'pose'"),
    "nan-literal": (lambda p: _rewritten(p, topic=COV, change=lambda m: json.dumps(
        {**m, "lambda_min_info": float("nan")}).encode()), "salvaged", "could not be decoded as JSON"),
    "overflow": (lambda p: _rewritten(p, topic=COV, change=lambda m: {**m, "lambda_min_info": 1e308}),
                 "values", "lambda_min_info_mean is inf"),
    "impossible-value": (lambda p: _rewritten(p, topic=COV, change=lambda m: {**m, "lambda_min_info": -5.0}),
                         "values", "lambda_min_info_mean = -5 is impossible"),
}


@pytest.fixture(scope="module")
def damaged_study(good_study, tmp_path_factory):
    """The study with one damage per file of P01 and P02, one file of P03 written in shuffled order, and the
    report of it (figures left out: they are drawn from the same trusted table; the slow test draws them)."""
    from experiment.app.cli import main

    root = tmp_path_factory.mktemp("damaged")
    data = root / "DATA"
    shutil.copytree(good_study.data, data, ignore=shutil.ignore_patterns("report", "backups"))
    files = sorted(p for who in ("P01", "P02") for p in (data / "trials" / who).rglob("*.mcap"))
    assert len(files) == len(DAMAGE)
    damaged = {}
    for (kind, (damage, _, _)), path in zip(DAMAGE.items(), files, strict=True):
        damage(path)
        damaged[kind] = path.relative_to(data).as_posix()
    shuffled = sorted((data / "trials" / "P03").rglob("*.mcap"))[0]
    _rewritten(shuffled, order=random.Random(2).shuffle)
    out = root / "report"
    text = io.StringIO()
    with pytest.MonkeyPatch.context() as mp, contextlib.redirect_stdout(text), contextlib.redirect_stderr(text):
        mp.setattr("analysis.report.build.draw_figures", lambda *a, **k: None)
        code = main(["report", str(data), "--out", str(out)])
    return {"data": data, "out": out, "code": code, "text": text.getvalue(), "damaged": damaged,
            "shuffled": shuffled.relative_to(data).as_posix(), "expected": good_study.expected}


@pytest.mark.parametrize("kind", list(DAMAGE))
def test_a_damaged_file_is_left_out_and_named(damaged_study, kind):
    assert damaged_study["code"] == 0 and "Traceback" not in damaged_study["text"]
    file = damaged_study["damaged"][kind]
    problems = pd.read_csv(damaged_study["out"] / "problems.csv").set_index("file")
    row = problems.loc[file]
    assert row["kind"] == DAMAGE[kind][1] and row["excluded"] == 1, row.to_dict()
    assert DAMAGE[kind][2] in row["message"], row["message"]
    assert f"  {file}: {row['kind']}: " in damaged_study["text"]  # also on the terminal
    trials = pd.read_csv(damaged_study["out"] / "trials.csv")
    assert file not in set(trials["file"])


def test_only_the_trustworthy_files_are_analysed_with_their_true_values(damaged_study):
    trials = pd.read_csv(damaged_study["out"] / "trials.csv")
    assert set(trials["participant"]) == {"P03", "P04", "P05"} and len(trials) == 24
    expected = damaged_study["expected"].set_index("file")
    for metric in ("lambda_min_info_mean", "completion_time_normalized", "path_length_m", "operator_effort"):
        got = trials.set_index("file")[metric]
        assert got.to_numpy() == pytest.approx(expected.loc[got.index, metric].to_numpy(), rel=1e-12, abs=1e-12)
    assert damaged_study["shuffled"] in set(trials["file"])  # out-of-order messages: the same trial
    results = json.loads((damaged_study["out"] / "results.json").read_text())
    for scenario in ("power_grid", "infrastructure_monitoring"):
        assert results["scenarios"][scenario]["lambda_min_info_mean"]["n_subjects"] == 3


def test_participants_check_names_the_changed_files(cli, damaged_study):
    o = cli("participants", "check", "--data", damaged_study["data"])
    assert o.code == 1 and "Traceback" not in o.err
    for file in damaged_study["damaged"].values():
        assert file in o.out


def test_a_data_folder_without_its_registry_is_reported_with_the_caveat(cli, study_copy, tmp_path, monkeypatch):
    monkeypatch.setattr("analysis.report.build.draw_figures", lambda *a, **k: None)
    (study_copy / "registry.sqlite").unlink()
    o = cli("report", study_copy, "--out", tmp_path / "rep")
    accepted(o, "note: registry.sqlite: registry: no registry.sqlite in the data folder: withdrawn participants "
                "and aborted attempts cannot be left out")
    problems = pd.read_csv(tmp_path / "rep" / "problems.csv")
    assert list(problems["kind"]) == ["registry"] and list(problems["excluded"]) == [0]


@pytest.mark.slow
def test_the_whole_report_with_its_figures_of_the_damaged_folder(cli, damaged_study, tmp_path):
    o = cli("report", damaged_study["data"], "--out", tmp_path / "full")
    accepted(o, f"not analysed ({len(DAMAGE)})")
    assert len(list((tmp_path / "full").glob("fig_*.png"))) > 3
