"""Property-based fuzzing (hypothesis) of navstudy's readers: no input makes them raise anything but
navstudy's own error types, and what they accept is trustworthy.

* the protocol loader (``experiment.protocol.parse_protocol``): arbitrary text, and the shipped protocol
  with arbitrary values, keys and sections rendered to TOML by tomlkit → a Protocol or a ProtocolError (a
  UserError);
* the MCAP reader (``experiment.log.reader.read_trial``) and what reads through it (``load_trial``,
  ``inspect_trial``, the report's ``read_trials``): arbitrary bytes, and a real small trial file with bytes
  flipped, overwritten, inserted or cut → a TrialLog / CorruptLogError / TrialFileError / AnalysisError; a
  log read as ``complete`` holds exactly the messages written;
* the CSV readers (``analysis.stats.tables.read_long_csv`` and the tests after it; the questionnaire's
  ``read_csv_answers``) → their data or AnalysisError / ParticipantsError.

Deterministic (``derandomize=True``, no example database) and modest in size, so the default suite stays fast.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import pytest
import tomlkit
from hostilekit import PROTOCOLS, messages_in_order
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from analysis.errors import AnalysisError
from experiment.log.reader import CorruptLogError, read_trial
from experiment.protocol import Protocol, ProtocolError, parse_protocol
from experiment.replay.verify import TrialFileError, load_trial
from participants.errors import ParticipantsError

FUZZ = settings(max_examples=150, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
FEW = settings(FUZZ, max_examples=60)

# ------------------------------------------------------------------------------------------ the protocol

PG_TEXT = (PROTOCOLS / "power_grid.toml").read_text()
PG = tomllib.loads(PG_TEXT)
KEYS = [(section, key) for section, table in PG.items() for key in table]

scalars = st.one_of(
    st.integers(-(2**63), 2**63 - 1), st.integers(-(10**30), 10**30),
    st.floats(allow_nan=True, allow_infinity=True), st.booleans(), st.text(max_size=20),
    st.sampled_from(["power_grid", "infrastructure_monitoring", "centroid", "point_on_path", "paper", "user", ""]),
)
values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=6) | st.dictionaries(st.text(max_size=8), inner,
                                                                                           max_size=4), max_leaves=12)


def _render(doc: dict) -> str:
    try:
        return tomlkit.dumps(doc)
    except Exception:  # a value TOML cannot hold (tomlkit refuses it): the loader never sees it
        return ""


def _loads(text: str) -> Protocol | None:
    try:
        return parse_protocol(text, "fuzz.toml")
    except ProtocolError as exc:
        message = str(exc)
        assert message and all(line.startswith("fuzz.toml") for line in message.splitlines()), message
        assert "Traceback" not in message
        return None


@FUZZ
@given(st.text(max_size=400))
def test_any_text_is_a_protocol_or_a_protocol_error(text):
    _loads(text)


@FUZZ
@given(cut=st.integers(0, len(PG_TEXT)), junk=st.text(max_size=40))
def test_a_protocol_cut_anywhere_or_with_junk_appended(cut, junk):
    _loads(PG_TEXT[:cut] + junk)


@FUZZ
@given(changes=st.lists(st.tuples(st.sampled_from(KEYS), values), min_size=1, max_size=4),
       extra=st.dictionaries(st.text(min_size=1, max_size=8), values, max_size=2),
       drop=st.lists(st.sampled_from(KEYS), max_size=2))
def test_the_protocol_with_arbitrary_values_keys_and_sections(changes, extra, drop):
    doc = {section: dict(table) for section, table in PG.items()}
    for (section, key), value in changes:
        doc[section][key] = value
    for section, key in drop:
        doc[section].pop(key, None)
    for name, value in extra.items():
        doc.setdefault(name, value if isinstance(value, dict) else {"x": value})
    protocol = _loads(_render(doc))
    if protocol is not None:  # what is accepted is within the bounds the loader promises
        assert 0 < protocol.time_limit <= 3600 and math.isfinite(protocol.dt)
        assert protocol.time_limit / protocol.dt <= 200_000 + 1


# ------------------------------------------------------------------------------------------------ MCAP


@pytest.fixture(scope="module")
def written(trial_file):
    _, msgs = messages_in_order(trial_file)
    return sorted((t, topic, repr(p)) for t, topic, p in msgs)


def _read(path: Path):
    try:
        return read_trial(path)
    except CorruptLogError as exc:
        assert str(path) in str(exc)
        return None


def _check_readers(path: Path, written) -> None:
    log = _read(path)
    if log is not None and log.complete and written is not None:  # passes every check: holds what was written
        got = sorted((t, topic, repr(p)) for topic, msgs in log.messages.items() for t, p in msgs)
        assert got == written
    if log is not None and not log.complete:
        assert log.salvaged or path.name.endswith(".partial")
    try:
        from experiment.replay.inspect import inspect_trial

        inspect_trial(load_trial(path))
    except TrialFileError as exc:
        assert "Traceback" not in str(exc)


@FUZZ
@given(st.binary(max_size=2000))
def test_any_bytes_are_a_log_or_a_corrupt_log_error(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("fuzz") / "x.mcap"
    path.write_bytes(data)
    _check_readers(path, None)


@FUZZ
@given(st.binary(max_size=600))
def test_bytes_after_the_magic(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("fuzz") / "x.mcap"
    path.write_bytes(b"\x89MCAP0\r\n" + data)
    _check_readers(path, None)


mutation = st.one_of(
    st.tuples(st.just("flip"), st.floats(0, 1, exclude_max=True), st.integers(1, 255)),
    st.tuples(st.just("overwrite"), st.floats(0, 1, exclude_max=True), st.binary(min_size=1, max_size=64)),
    st.tuples(st.just("insert"), st.floats(0, 1, exclude_max=True), st.binary(min_size=1, max_size=64)),
    st.tuples(st.just("cut"), st.floats(0, 1, exclude_max=True), st.just(b"")),
)


def _mutate(data: bytes, ops) -> bytes:
    buf = bytearray(data)
    for kind, where, arg in ops:
        at = int(where * len(buf)) if buf else 0
        if kind == "flip" and buf:
            buf[at] ^= arg
        elif kind == "overwrite":
            buf[at : at + len(arg)] = arg
        elif kind == "insert":
            buf[at:at] = arg
        elif kind == "cut":
            del buf[at:]
    return bytes(buf)


@FUZZ
@given(ops=st.lists(mutation, min_size=1, max_size=3))
def test_a_real_trial_file_damaged_anywhere(tmp_path_factory, trial_file, written, ops):
    path = tmp_path_factory.mktemp("fuzz") / trial_file.name
    path.write_bytes(_mutate(trial_file.read_bytes(), ops))
    _check_readers(path, written)


@FEW
@given(ops=st.lists(mutation, min_size=1, max_size=2))
def test_the_report_reader_on_a_damaged_file(tmp_path_factory, good_study, ops):
    from analysis.report.trial_table import read_trials

    data = tmp_path_factory.mktemp("fuzz") / "DATA"
    src = sorted((good_study.data / "trials" / "P01").rglob("*.mcap"))[0]
    dest = data / src.relative_to(good_study.data)
    dest.parent.mkdir(parents=True)
    dest.write_bytes(_mutate(src.read_bytes(), ops))
    try:
        table = read_trials(data, workers=1, require=False)
    except AnalysisError:
        return
    for _, row in table.trials.iterrows():  # whatever is analysed has finite, possible values
        assert math.isfinite(row["lambda_min_info_mean"]) and row["lambda_min_info_mean"] >= 0


# ------------------------------------------------------------------------------------------------- CSV

cells = st.one_of(st.sampled_from(["S1", "S2", "S3", "S4", "N", "CG-N", "CG-V", "CG-H", "", "NA", "nan", "inf",
                                   "-0", "1e400", " 3 ", '"', ",", "\n"]),
                  st.floats(allow_nan=True, allow_infinity=True).map(repr), st.text(max_size=6))
table_rows = st.lists(st.lists(cells, min_size=1, max_size=4), max_size=25)


def _csv(header: list[str], rows: list[list[str]]) -> str:
    return "\n".join(",".join(r) for r in [header, *rows]) + "\n"


@FUZZ
@given(header=st.permutations(["subject", "condition", "score"]), rows=table_rows, raw=st.booleans(),
       text=st.text(max_size=200))
def test_the_anova_csv_reader(tmp_path_factory, header, rows, raw, text):
    from analysis.stats.tables import read_long_csv

    path = tmp_path_factory.mktemp("fuzz") / "data.csv"
    path.write_text(text if raw else _csv(list(header), rows), encoding="utf-8")
    try:
        data = read_long_csv(path, dv="score", within="condition", subject="subject")
    except AnalysisError as exc:
        assert str(exc)
        return
    assert data["score"].map(lambda v: math.isnan(v) or math.isfinite(v)).all()  # never infinity


levelled = st.lists(st.tuples(st.sampled_from(["S1", "S2", "S3", "S4", "S5"]), st.sampled_from(["N", "CG-N", "CG-V"]),
                              st.one_of(st.floats(-1e6, 1e6), st.just(float("nan")), st.sampled_from([0.0, 1.0]))),
                    max_size=18)


@FEW
@given(rows=levelled, transform=st.sampled_from(["none", "arcsine", "sqrt"]))
def test_the_anova_on_any_table_read(tmp_path_factory, rows, transform):
    from analysis.stats.summary import rm_report
    from analysis.stats.tables import read_long_csv

    path = tmp_path_factory.mktemp("fuzz") / "data.csv"
    path.write_text(_csv(["subject", "condition", "score"], [[s, c, repr(v)] for s, c, v in rows]))
    try:
        data = read_long_csv(path, dv="score", within="condition", subject="subject")
        rm_report(data, dv="score", within="condition", subject="subject", transform=transform)
    except AnalysisError as exc:
        assert str(exc)


@pytest.fixture(scope="module")
def study():
    from participants.study import load_study

    return load_study(PROTOCOLS / "study.toml")


answer_cells = st.one_of(st.sampled_from(["P01", "P02", "power_grid", "infrastructure_monitoring", "N", "CG-N", "CG-V",
                                          "CG-H", "0", "1", "10", "11", "-1", "yes", "", "../x", "3.5", "nan"]),
                         st.text(max_size=5))


@FUZZ
@given(rows=st.lists(st.lists(answer_cells, min_size=1, max_size=6), max_size=20), sep=st.sampled_from([",", ";"]),
       raw=st.booleans(), text=st.text(max_size=200))
def test_the_questionnaire_csv_reader(tmp_path_factory, study, rows, sep, raw, text):
    from participants.questionnaire import read_csv_answers

    path = tmp_path_factory.mktemp("fuzz") / "answers.csv"
    header = ["participant", "scenario", "condition", "rating", "preferred"]
    path.write_text(text if raw else "\n".join(sep.join(r) for r in [header, *rows]) + "\n", encoding="utf-8")
    try:
        answers = read_csv_answers(path, study)
    except ParticipantsError as exc:
        assert str(exc)
        return
    for a in answers.values():  # what is accepted is complete and on the scale
        for scenario in study.scenario_names:
            assert set(a.ratings[scenario]) == set(study.conditions)
            assert all(0 <= r <= 10 for r in a.ratings[scenario].values())
            assert a.preferred[scenario] in study.conditions

