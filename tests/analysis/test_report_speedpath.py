"""The report's cheap path: the figures' series come from the first read of the trial files (no second
read), equal to :func:`trial_series` read separately; reading and drawing give the same table, the same
problems and byte-identical figure files with one process or two; beyond KEEP_SERIES_UP_TO files the
series are read again and the figures are the same."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import studykit

from analysis.report import study_figures, trial_table
from analysis.report.results import analyse_study, read_study
from analysis.report.trial_table import TrialSeries, read_trials, trial_series


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    st = studykit.make_study(tmp_path_factory.mktemp("speed"), n_participants=3)
    trials = st.data / "trials" / "P01" / "power_grid"
    first = sorted(trials.glob("*.mcap"))[0]
    # damaged and partial files beside the good ones: named, never analysed, no series
    shutil.copy(first, trials / "9_N_a7.mcap.partial")
    (trials / "9_N_a8.mcap").write_bytes(first.read_bytes()[:-4000])
    (trials / "9_N_a9.mcap").write_bytes(b"not an mcap file at all")
    return st.data


def _same_series(a: TrialSeries, b: TrialSeries) -> None:
    assert (a.file, a.condition) == (b.file, b.condition)
    for name in ("t_s", "lambda_min_info", "truth_xy", "estimate_xy"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y, equal_nan=True), name
    for name in ("t", "index", "x", "y"):
        assert np.array_equal(getattr(a.events, name), getattr(b.events, name), equal_nan=True), name
    assert (a.events.kind, a.events.by) == (b.events.kind, b.events.by)
    assert a.layout.source == b.layout.source
    for name in ("switches", "tiles"):
        x, y = getattr(a.layout, name), getattr(b.layout, name)
        assert (x is None and y is None) or np.array_equal(x, y), name


@pytest.mark.parametrize("workers", [1, 2])
def test_the_first_read_keeps_the_series_of_every_analysed_trial(data, workers):
    table = read_trials(data, workers=workers)
    assert set(table.series) == set(table.trials["file"])  # analysed trials only: no damaged or partial file
    excluded = {p.file for p in table.excluded}
    assert {"9_N_a7.mcap.partial", "9_N_a8.mcap", "9_N_a9.mcap"} <= {f.rsplit("/", 1)[-1] for f in excluded}
    assert not excluded & set(table.series)
    for file, kept in table.series.items():
        _same_series(kept, trial_series(data, file))


def test_one_or_two_readers_give_the_same_table(data):
    one, two = read_trials(data, workers=1), read_trials(data, workers=2)
    pd.testing.assert_frame_equal(one.trials, two.trials)
    assert one.problems == two.problems
    assert list(one.series) == list(two.series)
    for file in one.series:
        _same_series(one.series[file], two.series[file])


def test_beyond_the_limit_the_series_are_read_again(data, monkeypatch):
    metrics_only = read_trials(data, workers=1, series=False)
    assert metrics_only.series == {}
    monkeypatch.setattr(trial_table, "KEEP_SERIES_UP_TO", 0)
    table = read_trials(data, workers=1)
    assert table.series == {}
    pd.testing.assert_frame_equal(table.trials, metrics_only.trials)
    file = table.trials["file"].iloc[0]
    _same_series(table.series_of(file), trial_series(data, file))


def _draw(data: Path, out: Path, workers: int) -> dict[str, bytes]:
    study = read_study(data)
    figs = study_figures.draw_figures(study, analyse_study(study), out, workers=workers)
    assert figs.files and all(p.parent == out for p in figs.files)
    assert figs.tiles and all(r.who for r in figs.tiles.values())
    return {p.name: p.read_bytes() for p in figs.files}


def test_the_figures_do_not_read_the_trial_files_again(data, tmp_path, monkeypatch):
    study = read_study(data)
    results = analyse_study(study)

    def no_second_read(*args, **kwargs):
        raise AssertionError("a trial file was read a second time")

    monkeypatch.setattr(trial_table, "read_log", no_second_read)
    figs = study_figures.draw_figures(study, results, tmp_path, workers=1)
    assert figs.lambda_time and all(r.saved is not None for r in figs.lambda_time.values())


def test_one_or_two_drawing_processes_write_the_same_files(data, tmp_path, monkeypatch):
    one = _draw(data, tmp_path / "one", 1)
    two = _draw(data, tmp_path / "two", 2)
    assert list(one) == list(two)  # the same files in the same (drawing) order
    assert one == two  # byte for byte, PNG and SVG
    monkeypatch.setattr(trial_table, "KEEP_SERIES_UP_TO", 0)  # the series read again: the same figures
    assert _draw(data, tmp_path / "again", 2) == one
