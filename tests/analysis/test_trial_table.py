"""The trial table: the fast log reader against read_trial, metrics recomputed from the messages against
known values, the cross-check with /trial/outcome, attempt selection and the list of problems."""

from __future__ import annotations

import math
import shutil
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
import studykit

from analysis.errors import AnalysisError
from analysis.report import figures
from analysis.report.trial_table import (
    NO_DATA_FOLDER,
    NO_TRIALS,
    NOT_A_FOLDER,
    TrialSeries,
    read_trials,
    representative,
)
from experiment.log import format as lf
from experiment.log.metrics import DIAGNOSTIC_METRICS, METRICS, Events, Layout, compute_metrics, protocol_layout
from experiment.log.reader import read_log, read_trial


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> studykit.Study:
    return studykit.make_study(tmp_path_factory.mktemp("tt"), n_participants=4, tamper=("P02", "power_grid", "CG-V"))


@pytest.fixture(scope="module")
def table(study):
    return read_trials(study.data)


def test_fast_reader_equals_read_trial(tmp_path):
    rng = np.random.default_rng(0)
    sig = studykit.trial_signals(1, "infrastructure_monitoring", "CG-V", 2.0, rng)
    exp = studykit.expected_metrics(sig, "infrastructure_monitoring", 2.0)
    md = studykit.metadata("P01", "infrastructure_monitoring", "CG-V", 1, 2.0)
    path = studykit.write_trial(tmp_path / "t.mcap", md, sig, studykit.outcome_of(exp, 2.0), scene=True)
    everything = tuple(lf.CHANNELS)
    fast = read_log(path, everything)
    slow = read_trial(path)
    assert fast.reader == "fast"
    assert fast.metadata == slow.metadata
    assert fast.complete and not fast.salvaged
    assert set(fast.topics) == set(slow.messages)
    for topic, msgs in slow.messages.items():
        assert fast.topics[topic].times.tolist() == [t for t, _ in msgs], topic
        assert fast.topics[topic].payloads == [p for _, p in msgs], topic


def test_partial_and_truncated_files_fall_back_to_read_trial(tmp_path):
    rng = np.random.default_rng(0)
    sig = studykit.trial_signals(0, "power_grid", "N", 2.0, rng)
    md = studykit.metadata("P01", "power_grid", "N", 1, 2.0)
    path = studykit.write_trial(tmp_path / "t.mcap", md, sig, None)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    log = read_log(cut)
    assert log.reader == "read_trial" and log.salvaged and not log.complete
    part = tmp_path / "p.mcap.partial"
    shutil.copy(path, part)
    log = read_log(part)
    assert log.reader == "read_trial" and not log.complete


def test_recomputed_metrics_equal_the_known_values(study, table):
    df = table.trials
    assert len(df) == len(study.expected) == 4 * 2 * 4
    merged = df.merge(study.expected, on=["participant", "scenario", "condition", "file"], suffixes=("", "_known"))
    assert len(merged) == len(df)
    for m in METRICS:
        if f"{m}_known" not in merged:  # the diagnostics' metrics: these synthetic logs have no such topic
            assert m in DIAGNOSTIC_METRICS and merged[m].isna().all(), m
            continue
        got = merged[m].astype(float).to_numpy()
        known = merged[f"{m}_known"].astype(float).to_numpy()
        np.testing.assert_allclose(got, known, rtol=1e-9, atol=1e-12, err_msg=m)
    assert (merged["completed"] == merged["completed_known"]).all()
    # power grid: switches, no tiles; monitoring: tiles, no switches
    pg = df[df["scenario"] == "power_grid"]
    assert pg["tile_difference"].isna().all() and pg["switches_activated"].notna().all()
    im = df[df["scenario"] == "infrastructure_monitoring"]
    assert im["switches_activated"].isna().all()
    assert (im["tile_difference"] == im["tiles_estimated"] - im["tiles_real"]).all()
    assert df["completion_time_normalized"].between(0, 1).all()
    assert set(df["reader"]) == {"fast"}


def test_lambda_mean_is_the_mean_of_the_logged_values(study, table):
    row = table.trials.iloc[5]
    log = read_trial(study.data / row["file"])
    lam = [p["lambda_min_info"] for p in log.payloads(lf.TOPIC_COVARIANCE)]
    assert row["lambda_min_info_mean"] == pytest.approx(sum(lam) / len(lam), rel=1e-12)


def test_an_outcome_that_disagrees_is_noted_and_the_recomputed_value_kept(study, table):
    df = table.trials
    row = df[(df["participant"] == "P02") & (df["scenario"] == "power_grid") & (df["condition"] == "CG-V")].iloc[0]
    assert "/trial/outcome says lambda_min_info_mean" in row["notes"]
    assert "/trial/outcome says switches_activated = 5, recomputed 4" in row["notes"]
    known = study.expected.set_index("file").loc[row["file"], "lambda_min_info_mean"]
    assert row["lambda_min_info_mean"] == pytest.approx(known)
    others = df.drop(index=row.name)
    assert (others["notes"] == "").all(), others.loc[others["notes"] != "", "notes"].tolist()


def _copy_study(study, tmp_path: Path) -> Path:
    data = tmp_path / "DATA"
    shutil.copytree(study.data, data)
    return data


def test_excluded_files_are_named(study, tmp_path):
    data = _copy_study(study, tmp_path)
    trials = data / "trials" / "P01" / "power_grid"
    first = sorted(trials.glob("*.mcap"))[0]
    # a .partial of an aborted attempt, a truncated (killed) file, a file that is not MCAP, a counterfactual
    shutil.copy(first, trials / "9_N_a7.mcap.partial")
    (trials / "9_N_a8.mcap").write_bytes(first.read_bytes()[:-4000])
    (trials / "9_N_a9.mcap").write_bytes(b"not an mcap file at all")
    rng = np.random.default_rng(0)
    sig = studykit.trial_signals(0, "power_grid", "CG-H", 2.0, rng)
    md = studykit.metadata("P01", "power_grid", "CG-H", 5, 2.0, counterfactual_of="ab" * 32)
    studykit.write_trial(data / "trials" / "P01" / "power_grid" / "replay" / "x_CG-H_a5.mcap", md, sig, None)
    t = read_trials(data)
    kinds = {p.file.rsplit("/", 1)[-1]: p.kind for p in t.excluded}
    assert kinds["9_N_a7.mcap.partial"] == "partial"
    assert kinds["9_N_a8.mcap"] == "salvaged"
    assert kinds["9_N_a9.mcap"] == "unreadable"
    assert kinds["x_CG-H_a5.mcap"] == "counterfactual"
    assert len(t.trials) == len(study.expected)  # nothing excluded was analysed
    salvaged = next(p for p in t.excluded if p.kind == "salvaged")
    assert "salvaged" in salvaged.message or "footer" in salvaged.message


def test_only_the_latest_complete_attempt_is_analysed(study, tmp_path):
    data = _copy_study(study, tmp_path)
    old = study.expected.iloc[0]
    folder = (data / old["file"]).parent
    pos = Path(old["file"]).name.split("_")[0]
    rng = np.random.default_rng(3)
    sig = studykit.trial_signals(3, old["scenario"], old["condition"], 3.0, rng)
    md = studykit.metadata(old["participant"], old["scenario"], old["condition"], 2, 3.0)
    new = studykit.write_trial(folder / f"{pos}_{old['condition']}_a2.mcap", md, sig, None)
    t = read_trials(data)
    rows = t.trials[(t.trials["participant"] == old["participant"]) & (t.trials["scenario"] == old["scenario"])]
    row = rows[rows["condition"] == old["condition"]].iloc[0]
    assert row["attempt"] == 2 and row["file"].endswith(new.name)
    assert "no /trial/outcome message" in row["notes"]
    assert "the registry has no attempt for this file" in row["notes"]
    sup = [p for p in t.problems if p.kind == "superseded"]
    assert [p.file for p in sup] == [old["file"]]


def test_registry_status_and_withdrawal_exclude_trials(study, tmp_path):
    from participants.registry import Registry

    data = _copy_study(study, tmp_path)
    Registry(data).withdraw("P04", "changed their mind")
    t = read_trials(data)
    assert "P04" not in set(t.trials["participant"])
    withdrawn = [p for p in t.problems if p.kind == "withdrawn"]
    assert len(withdrawn) == 8 and all("changed their mind" in p.message for p in withdrawn)


def test_no_trials_and_not_a_data_folder_give_exact_messages(tmp_path):
    with pytest.raises(AnalysisError) as e:
        read_trials(tmp_path / "nope")
    assert str(e.value) == NOT_A_FOLDER.format(path=tmp_path / "nope")
    with pytest.raises(AnalysisError) as e:
        read_trials(tmp_path)
    assert str(e.value) == NO_DATA_FOLDER.format(path=tmp_path)
    (tmp_path / "trials").mkdir()
    with pytest.raises(AnalysisError) as e:
        read_trials(tmp_path)
    assert str(e.value) == (
        f"{tmp_path}: no complete trial files to analyse (looked for trials/<participant>/<scenario>/*.mcap)"
    )
    assert str(e.value) == NO_TRIALS.format(path=tmp_path, extra="")
    (tmp_path / "trials" / "P01" / "power_grid").mkdir(parents=True)
    (tmp_path / "trials" / "P01" / "power_grid" / "1_N_a1.mcap.partial").write_bytes(b"\x89MCAP0\r\n")
    with pytest.raises(AnalysisError, match="found only: partial files"):
        read_trials(tmp_path)


def test_completion_from_the_ended_flag_when_there_is_no_event(tmp_path):
    rng = np.random.default_rng(0)
    sig = studykit.trial_signals(0, "infrastructure_monitoring", "CG-H", 2.0, rng)
    sig["events"] = [e for e in sig["events"] if e[1]["kind"] != "operator_ended"]
    md = studykit.metadata("P01", "infrastructure_monitoring", "CG-H", 1, 4.0)
    path = studykit.write_trial(tmp_path / "t.mcap", md, sig, None)
    m = compute_metrics(read_log(path))
    assert m.completed and m.ended_by == "operator"
    assert m.values["completion_time_s"] == pytest.approx(sig["end_ns"] / 1e9)
    assert m.values["completion_time_normalized"] == pytest.approx(sig["end_ns"] / 1e9 / 4.0)
    assert any("ended = true" in n for n in m.notes)


def test_three_switches_run_to_the_limit(tmp_path):
    rng = np.random.default_rng(0)
    sig = studykit.trial_signals(1, "power_grid", "N", 2.0, rng)  # odd participant, N: 3 switches only
    md = studykit.metadata("P01", "power_grid", "N", 1, 2.0)
    m = compute_metrics(read_log(studykit.write_trial(tmp_path / "t.mcap", md, sig, None)))
    assert not m.completed and m.ended_by == "time_limit"
    assert m.values["switches_activated"] == 3
    assert m.values["completion_time_s"] == 2.0 and m.values["completion_time_normalized"] == 1.0


def test_the_layout_is_the_protocol_s_in_the_log():
    # the shipped protocols as a log carries them: the 100 tiles of #2 and the 4 switches of #1 (the paper's)
    shipped = resources.files("protocols")
    text = (shipped / "infrastructure_monitoring.toml").read_text(encoding="utf-8")
    lay = protocol_layout(text, "infrastructure_monitoring")
    assert lay.tiles.shape == (100, 2) and len(np.unique(lay.tiles, axis=0)) == 100
    lay = protocol_layout((shipped / "power_grid.toml").read_text(encoding="utf-8"), "power_grid")
    assert lay.switches.shape == (4, 2) and lay.tiles is None
    assert protocol_layout("this is [not toml").tiles is None
    assert protocol_layout("").source == "none"


def _series(layout: Layout, idx: list[int]) -> TrialSeries:
    n = len(idx)
    events = Events(
        t=np.arange(n, dtype=float),
        kind=["tile_visited"] * n,
        index=np.array(idx),
        by=["real"] * n,
        x=np.arange(n, dtype=float),
        y=np.zeros(n),
    )
    xy = np.zeros((2, 2))
    return TrialSeries("f.mcap", "N", np.zeros(2), np.ones(2), xy, xy, events, layout)


def test_the_tiles_figure_draws_the_layout_of_the_logs_and_never_fits_one():
    centres = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    got, source = figures.tile_centres_of({"N": _series(Layout(tiles=centres, source="protocol_toml"), [0, 3])})
    np.testing.assert_array_equal(got, centres)
    assert source == "protocol_toml"
    # without a layout in the logs the visits are drawn where they happened: no grid is guessed, even
    # from visits that lie on one
    assert figures.tile_centres_of({"N": _series(Layout(), [0, 1, 2, 3, 5, 7])}) == (None, "none")
    fig, source = figures.tiles_figure({"N": _series(Layout(), [0, 1, 2])}, title="t")
    assert source == "none" and fig.axes


def test_representative_is_the_participant_closest_to_the_median(table):
    who = representative(table.trials, "power_grid", "lambda_min_info_mean", ["N", "CG-N", "CG-V", "CG-H"])
    # λ scales with (1 + 0.1·participant index): the median participant of P01..P04 is P02 or P03
    assert who in {"P02", "P03"}
    assert not math.isnan(table.trials["lambda_min_info_mean"].mean())


def test_a_registry_without_attempts_gives_one_caveat(tmp_path):
    from participants.registry import Registry
    from participants.study import load_study

    data = tmp_path / "DATA"
    Registry(data, create=True)
    rng = np.random.default_rng(0)
    for pi, c in enumerate(studykit.CONDITIONS):
        sig = studykit.trial_signals(pi, "power_grid", c, 1.0, rng)
        md = studykit.metadata("P01", "power_grid", c, 1, 1.0)
        studykit.write_trial(data / "trials" / "P01" / "power_grid" / f"{pi + 1}_{c}_a1.mcap", md, sig, None)
    assert load_study(studykit.STUDY_FILE)  # the registry is usable but records nothing
    t = read_trials(data)
    assert len(t.trials) == 4
    assert not t.trials["notes"].str.contains("registry").any()
    caveats = [p for p in t.problems if not p.excluded]
    assert [p.kind for p in caveats] == ["registry"] and "no trial attempts" in caveats[0].message


def test_aborted_attempts_of_the_registry_are_listed(study, tmp_path):
    from participants.registry import Registry
    from participants.study import load_study

    data = _copy_study(study, tmp_path)
    reg = Registry(data)
    std = load_study(studykit.STUDY_FILE)
    p = reg.add_participant(std, simulated=True).pseudonym
    scenario, position, condition = reg.plan(p).plan.trials()[0]
    a1 = reg.start_attempt(std, p, scenario, position, condition)
    rng = np.random.default_rng(0)
    sig = studykit.trial_signals(0, scenario, condition, 1.0, rng)
    md = studykit.metadata(p, scenario, condition, a1.attempt, 1.0)
    done = studykit.write_trial(data / (a1.path + ".tmp"), md, sig, None)
    done.rename(data / (a1.path + ".partial"))
    reg.abort_attempt(a1.id, "the device lost power")
    a2 = reg.start_attempt(std, p, scenario, position, condition)
    reg.abort_attempt(a2.id, "stopped before the start")
    t = read_trials(data)
    assert p not in set(t.trials["participant"])
    by_file = {q.file: q for q in t.excluded}
    part = by_file[a1.path + ".partial"]
    assert part.kind == "partial" and "aborted (the device lost power)" in part.message
    assert by_file[a2.path].kind == "aborted" and "stopped before the start" in by_file[a2.path].message
