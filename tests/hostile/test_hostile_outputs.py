"""Nothing overwritten without being asked, and nothing lost when two runs meet.

Every output that names a file refuses an existing one unless ``--force`` is given (``anova --json``,
``plan --json``, ``report --out``, ``export --out``), and never writes over its own input; trial files are
never replaced: a re-run of ``navstudy trial`` gets the next attempt number, and two runs started at once
into one folder must both keep their files."""

from __future__ import annotations

import hashlib
import multiprocessing
import random

import pytest
from hostilekit import accepted, refused

CSV = "s,c,v\n" + "".join(f"S{i},{c},{random.Random(i * 7 + j).random():.4f}\n"
                          for i in range(6) for j, c in enumerate(("N", "CG-N", "CG-V")))


def _digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture
def csv_file(tmp_path):
    path = tmp_path / "data.csv"
    path.write_text(CSV)
    return path


ANOVA = ["--dv", "v", "--within", "c", "--subject", "s"]


def test_anova_json_refuses_an_existing_file_unless_forced(cli, csv_file, tmp_path):
    out = tmp_path / "results.json"
    out.write_text("my notes\n")
    refused(cli("anova", csv_file, *ANOVA, "--json", out), f"--json {out} exists: it is not replaced unless you "
                                                           "give --force")
    assert out.read_text() == "my notes\n"
    accepted(cli("anova", csv_file, *ANOVA, "--json", out, "--force"), f"wrote {out}")
    assert out.read_text().startswith("{")


def test_anova_json_never_writes_over_its_input(cli, csv_file):
    refused(cli("anova", csv_file, *ANOVA, "--json", csv_file, "--force"), "is the input file itself")
    assert csv_file.read_text() == CSV


def test_anova_json_on_a_full_disk_says_so(cli, csv_file):
    refused(cli("anova", csv_file, *ANOVA, "--json", "/dev/full", "--force"),
            "cannot write /dev/full: No space left on device")


def test_plan_json_refuses_an_existing_file_unless_forced(cli, tmp_path):
    out = tmp_path / "plan.json"
    out.write_text("keep\n")
    refused(cli("plan", tmp_path / "DATA", "--json", out), f"--json {out} exists")
    assert out.read_text() == "keep\n"
    accepted(cli("plan", tmp_path / "DATA", "--json", out, "--force"), f"wrote {out}")


def test_report_refuses_a_folder_that_holds_a_report_unless_forced(cli, study_copy, tmp_path, monkeypatch):
    monkeypatch.setattr("analysis.report.build.draw_figures", lambda *a, **k: None)
    out = tmp_path / "rep"
    accepted(cli("report", study_copy, "--out", out))
    before = {p.name: _digest(p) for p in out.iterdir()}
    refused(cli("report", study_copy, "--out", out), f"{out} already holds a report (report.html, results.json",
            "it is not replaced unless you give --force")
    assert {p.name: _digest(p) for p in out.iterdir()} == before
    accepted(cli("report", study_copy, "--out", out, "--force"))


def test_report_default_folder_is_not_replaced_either(cli, study_copy, monkeypatch):
    monkeypatch.setattr("analysis.report.build.draw_figures", lambda *a, **k: None)
    accepted(cli("report", study_copy))
    refused(cli("report", study_copy), f"{study_copy / 'report'} already holds a report")


def test_report_out_that_is_a_file_is_refused(cli, study_copy, csv_file):
    refused(cli("report", study_copy, "--out", csv_file), f"the report folder {csv_file} is a file")
    assert csv_file.read_text() == CSV


def test_export_refuses_a_folder_that_holds_the_tables(cli, study_copy, tmp_path):
    out = tmp_path / "tables"
    accepted(cli("export", study_copy, "--out", out), "trials:")
    before = {p.name: _digest(p) for p in out.iterdir()}
    refused(cli("export", study_copy, "--out", out), f"{out} already holds trials.csv",
            "not replaced unless you give --force")
    assert {p.name: _digest(p) for p in out.iterdir()} == before


def test_export_force_replaces_the_tables(cli, study_copy, tmp_path):
    out = tmp_path / "tables"
    accepted(cli("export", study_copy, "--out", out))
    accepted(cli("export", study_copy, "--out", out, "--force"))


def test_export_out_that_is_a_file_is_refused(cli, study_copy, csv_file):
    refused(cli("export", study_copy, "--out", csv_file), f"--out {csv_file} is a file")


# ----------------------------------------------------------------------------------------- trial files


def _trial(protocol, out, seed="4"):
    return ["trial", "--scenario", "power_grid", "--condition", "N", "--seed", seed, "--protocol", str(protocol),
            "--out", str(out)]


def test_a_re_run_is_a_new_attempt_and_the_first_file_is_kept(cli, short_protocol_file, tmp_path):
    accepted(cli(*_trial(short_protocol_file, tmp_path)))
    (first,) = tmp_path.glob("*.mcap")
    digest = _digest(first)
    accepted(cli(*_trial(short_protocol_file, tmp_path)), "_a2.mcap")
    assert sorted(p.name for p in tmp_path.glob("*.mcap")) == ["SIM_power_grid_N_s4_a1.mcap",
                                                               "SIM_power_grid_N_s4_a2.mcap"]
    assert _digest(first) == digest


def _run_at_the_barrier(argv, barrier, results):
    import contextlib
    import io

    from experiment.app.cli import main

    barrier.wait()
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            code = main(argv)
        results.put((code, err.getvalue()))
    except BaseException as exc:  # what a person would see as a traceback
        results.put(("traceback", f"{type(exc).__name__}: {exc}"))


def _simultaneous_trials(protocol, out, n=3):
    import experiment.devices  # noqa: F401 - imported before the fork
    import experiment.trial  # noqa: F401

    ctx = multiprocessing.get_context("fork")
    barrier, results = ctx.Barrier(n), ctx.Queue()
    procs = [ctx.Process(target=_run_at_the_barrier, args=(_trial(protocol, out), barrier, results)) for _ in range(n)]
    for p in procs:
        p.start()
    got = [results.get(timeout=120) for _ in procs]
    for p in procs:
        p.join(timeout=60)
    return got


def test_simultaneous_trials_into_one_folder_never_overwrite(short_protocol_file, tmp_path):
    got = _simultaneous_trials(short_protocol_file, tmp_path)
    files = sorted(tmp_path.glob("*.mcap*"))
    assert files and all(f.name.endswith(".mcap") for f in files)  # whole files only, no .partial left
    assert sum(code == 0 for code, _ in got) == len(files)  # one file per run that says it made one
    from experiment.log.reader import read_trial

    assert all(read_trial(f).complete for f in files)


def test_a_run_that_loses_the_race_for_an_attempt_takes_the_next(cli, short_protocol_file, tmp_path, monkeypatch):
    import experiment.trial
    from experiment.log.format import partial_path

    real = experiment.trial.TrialWriter
    raced = []

    def other_run_first(path, *args, **kwargs):  # the other run opens this attempt's .partial just before us
        if not raced:
            raced.append(path)
            partial_path(path).write_bytes(b"\x89MCAP0\r\n")
        return real(path, *args, **kwargs)

    monkeypatch.setattr(experiment.trial, "TrialWriter", other_run_first)
    o = cli(*_trial(short_protocol_file, tmp_path))
    accepted(o, "_a2.mcap")
    assert partial_path(raced[0]).read_bytes() == b"\x89MCAP0\r\n"  # the other run's file is untouched
