"""The study report: results.json structure and numbers, the self-contained HTML, figures, CSVs, LaTeX, the
``navstudy report`` command, and the failure modes (no trials, undefined ANOVA, excluded files)."""

from __future__ import annotations

import html
import json
import re
import shutil

import pandas as pd
import pytest
import studykit

from analysis.report.build import build_report
from analysis.report.measures import SIMULATED_NOTICE
from analysis.report.trial_table import NO_TRIALS
from analysis.stats.summary import report_dict
from experiment.app.cli import main as run_cli  # the command as a user runs it
from participants.registry import QuestionnaireAnswers, Registry

METRICS_1 = ["completion_time_normalized", "lambda_min_info_mean", "perceived_effectiveness"]
METRICS_2 = ["completion_time_normalized", "lambda_min_info_mean", "tile_difference", "perceived_effectiveness"]
TRANSFORMS = {
    "completion_time_normalized": "arcsine",
    "lambda_min_info_mean": "none",
    "tile_difference": "none",
    "perceived_effectiveness": "sqrt",
}


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("report")
    st = studykit.make_study(root, n_participants=5, tamper=("P03", "infrastructure_monitoring", "N"))
    trials = st.data / "trials" / "P01" / "power_grid"
    shutil.copy(sorted(trials.glob("*.mcap"))[0], trials / "9_N_a3.mcap.partial")
    cut = sorted(trials.glob("*.mcap"))[1]
    (trials / "9_CG-N_a4.mcap").write_bytes(cut.read_bytes()[: cut.stat().st_size // 2])
    return st, build_report(st.data)


def test_results_json_structure(built):
    st, res = built
    results = json.loads(res.results_json.read_text(encoding="utf-8"))
    assert results["simulated"] is True
    assert list(results["scenarios"]) == ["power_grid", "infrastructure_monitoring"]
    assert list(results["scenarios"]["power_grid"]) == METRICS_1
    assert list(results["scenarios"]["infrastructure_monitoring"]) == METRICS_2
    for per in results["scenarios"].values():
        for metric, rep in per.items():
            assert "error" not in rep, rep.get("error")
            assert rep["dv"] == metric
            assert rep["transform"] == TRANSFORMS[metric]
            assert rep["levels"] == ["N", "CG-N", "CG-V", "CG-H"]
            assert set(rep) >= {"descriptives", "sphericity", "anova", "posthoc", "friedman", "wilcoxon", "apa"}
            assert rep["n_subjects"] == 5
    assert results["preferences"] == {
        "power_grid": {"N": 1, "CG-N": 0, "CG-V": 2, "CG-H": 2},
        "infrastructure_monitoring": {"N": 1, "CG-N": 0, "CG-V": 1, "CG-H": 3},
    }
    assert res.preferences == results["preferences"]


def test_anova_in_results_equals_report_dict_on_the_trials_table(built):
    st, res = built
    results = json.loads(res.results_json.read_text(encoding="utf-8"))
    trials = pd.read_csv(res.trials_csv)
    assert len(trials) == 40
    for scenario, per in results["scenarios"].items():
        for metric, rep in per.items():
            if metric == "perceived_effectiveness":
                q = pd.read_csv(res.questionnaire_csv)
                data = q[q["scenario"] == scenario].rename(columns={"rating": metric})
            else:
                data = trials[trials["scenario"] == scenario]
            direct = report_dict(
                data[["participant", "condition", metric]],
                dv=metric,
                within="condition",
                subject="participant",
                transform=TRANSFORMS[metric],
            )
            assert rep["anova"]["F"] == pytest.approx(direct["anova"]["F"], rel=1e-12)
            assert rep["anova"]["reported"] == pytest.approx(direct["anova"]["reported"], rel=1e-12)
            assert rep["apa"] == direct["apa"]


def test_recomputed_values_reach_the_report(built):
    st, res = built
    trials = pd.read_csv(res.trials_csv)
    known = st.expected.set_index("file")["lambda_min_info_mean"]
    got = trials.set_index("file")["lambda_min_info_mean"]
    pd.testing.assert_series_equal(got.sort_index(), known.sort_index(), check_names=False, rtol=1e-12)
    results = json.loads(res.results_json.read_text(encoding="utf-8"))
    desc = results["scenarios"]["power_grid"]["lambda_min_info_mean"]["descriptives"]
    sub = st.expected[st.expected["scenario"] == "power_grid"]
    for d in desc:
        assert d["mean"] == pytest.approx(sub.loc[sub["condition"] == d["level"], "lambda_min_info_mean"].mean())


def test_html_is_self_contained_and_starts_with_the_notice(built):
    st, res = built
    text = res.html.read_text(encoding="utf-8")
    assert text.splitlines()[0] == f"<!-- {SIMULATED_NOTICE} -->"
    body = text.split("<body>", 1)[1].lstrip()
    assert body.startswith(f'<p class="banner">{SIMULATED_NOTICE}</p>')
    srcs = re.findall(r'src="([^"]*)"', text)
    assert len(srcs) >= 10
    assert all(s.startswith("data:image/png;base64,") for s in srcs)
    assert not re.search(r"<(script|link|iframe)\b", text)
    assert "http://" not in text and "https://" not in text
    for metric in METRICS_2:
        assert f'id="infrastructure-monitoring-{metric.replace("_", "-")}"' in text
    ids = re.findall(r'id="([^"]+)"', text)
    assert len(ids) == len(set(ids))
    assert "Mauchly" in text and "Friedman" in text and "Bonferroni" in text
    # the data notes name the excluded files and the tampered outcome
    assert "9_N_a3.mcap.partial" in text and "9_CG-N_a4.mcap" in text
    assert "/trial/outcome says switches_activated" not in text  # not tampered in this scenario
    assert "/trial/outcome says lambda_min_info_mean" in text


def test_figures_and_tables_are_written(built):
    st, res = built
    names = {p.name for p in res.figures}
    for s, metrics in (("power_grid", METRICS_1), ("infrastructure_monitoring", METRICS_2)):
        for m in metrics:
            assert f"fig_{s}_{m}.png" in names and f"fig_{s}_{m}.svg" in names
        assert f"fig_{s}_lambda_time.png" in names
    assert "fig_infrastructure_monitoring_tiles.png" in names and "fig_preferences.svg" in names
    for p in res.figures:
        assert p.exists() and p.parent == res.out_dir
        head = p.read_bytes()[:8]
        assert head == b"\x89PNG\r\n\x1a\n" if p.suffix == ".png" else b"<svg" in p.read_bytes()[:400]
    q = pd.read_csv(res.questionnaire_csv)
    assert list(q.columns) == ["participant", "scenario", "condition", "rating", "simulated"]
    assert len(q) == 5 * 2 * 4
    problems = pd.read_csv(res.problems_csv)
    assert set(problems.loc[problems["excluded"] == 1, "kind"]) >= {"partial", "salvaged"}
    assert any("9_N_a3.mcap.partial" in line for line in res.excluded)
    tex = res.tex.read_text(encoding="utf-8")
    assert tex.count("one-way repeated-measures ANOVA") == 7
    assert "\\eta_p^2" in tex and "Friedman" in tex and "Wilcoxon" in tex


def test_headlines(built):
    st, res = built
    assert len(res.headlines) == 7 and all(h.ok for h in res.headlines)
    lines = res.summary_lines()
    assert lines[0] == SIMULATED_NOTICE
    assert any(line.startswith("infrastructure_monitoring / tile_difference: F(") for line in lines)
    assert res.n_participants == 5 and res.n_trials == 40 and res.simulated


def test_an_undefined_anova_is_reported_not_raised(tmp_path):
    st = studykit.make_study(tmp_path, n_participants=4, questionnaires=False, operator="omega6", simulated=False)
    reg = Registry(st.data)
    for p in st.participants:
        ratings = {s: dict.fromkeys(studykit.CONDITIONS, 5) for s in studykit.RATING}
        prefs = dict.fromkeys(studykit.RATING, "CG-H")
        reg.add_questionnaire(p, QuestionnaireAnswers(ratings, prefs), source="api")
    res = build_report(st.data, tmp_path / "out", draw=False)
    results = json.loads(res.results_json.read_text(encoding="utf-8"))
    assert results["simulated"] is False
    pe = results["scenarios"]["power_grid"]["perceived_effectiveness"]
    assert "all 16 values of 'perceived_effectiveness' are equal" in pe["error"]
    text = res.html.read_text(encoding="utf-8")
    assert SIMULATED_NOTICE not in text and "<img" not in text and not res.figures
    assert "Not computed: all 16 values of 'perceived_effectiveness' are equal" in html.unescape(text)
    assert results["preferences"]["power_grid"] == {"N": 0, "CG-N": 0, "CG-V": 0, "CG-H": 4}
    bad = [h for h in res.headlines if not h.ok]
    assert {h.metric for h in bad} == {"perceived_effectiveness"}


def test_command(built, tmp_path, capsys):
    st, _ = built
    out = tmp_path / "rep"
    assert run_cli(["report", str(st.data), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert text.splitlines()[0] == SIMULATED_NOTICE
    assert "power_grid / completion_time_normalized: F(" in text
    assert f"report: {out / 'report.html'}" in text
    assert (out / "results.json").exists()
    empty = tmp_path / "empty"
    (empty / "trials").mkdir(parents=True)
    assert run_cli(["report", str(empty)]) == 2
    err = capsys.readouterr().err
    assert err == f"navstudy report: error: {NO_TRIALS.format(path=empty, extra='')}\n"
    assert run_cli(["report", str(tmp_path / "missing")]) == 2
    assert "no such folder" in capsys.readouterr().err


def test_a_missing_trial_drops_the_participant_and_is_named(built, tmp_path):
    st, _ = built
    data = tmp_path / "DATA"
    shutil.copytree(st.data, data, ignore=shutil.ignore_patterns("report"))
    lost = st.expected[(st.expected["participant"] == "P05") & (st.expected["scenario"] == "power_grid")].iloc[0]
    (data / lost["file"]).unlink()
    res = build_report(data, draw=False)
    results = json.loads(res.results_json.read_text(encoding="utf-8"))
    rep = results["scenarios"]["power_grid"]["lambda_min_info_mean"]
    assert rep["dropped_subjects"] == ["P05"] and rep["n_subjects"] == 4
    assert results["scenarios"]["infrastructure_monitoring"]["lambda_min_info_mean"]["n_subjects"] == 5
    text = res.html.read_text(encoding="utf-8")
    assert "power_grid / lambda_min_info_mean: P05 (incomplete" in text
    assert any(lost["file"] in line and "missing" in line for line in res.excluded)


def test_an_unreadable_registry_stops_the_report_with_a_message(built, tmp_path, capsys):
    import shutil

    st, _ = built
    copy = tmp_path / "copy"
    shutil.copytree(st.data, copy, ignore=shutil.ignore_patterns("registry.sqlite*"))
    (copy / "registry.sqlite").write_bytes(b"this is not an SQLite file, but it is where the registry goes")
    assert run_cli(["report", str(copy), "--out", str(tmp_path / "rep")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("navstudy report: error: ") and err.count("\n") == 1
    # the registry's own message (participants.registry words it) names the file; the analysis says why it stops
    assert str(copy / "registry.sqlite") in err and "withdrawn participants" in err
    assert not (tmp_path / "rep" / "results.json").exists()


def test_the_page_escapes_what_comes_from_the_data(built, tmp_path):
    st, _ = built
    data = tmp_path / "study <b>&'x\""
    shutil.copytree(st.data, data, ignore=shutil.ignore_patterns("report"))
    res = build_report(data, tmp_path / "out", draw=False)
    text = res.html.read_text(encoding="utf-8")
    assert "<b>&" not in text
    assert "<title>" + SIMULATED_NOTICE + " — navstudy report — study &lt;b&gt;&amp;&#39;x&#34;</title>" in text
    assert html.unescape(text.split("<code>", 1)[1].split("</code>", 1)[0]) == str(data)
