"""The report's power section: present (HTML and LaTeX, with the document's numbers and the power-curve figure)
when the data folder has power/power.json, absent without one; a damaged power.json stops the report with one
line naming the file and what is wrong."""

from __future__ import annotations

import html
import json
import shutil

import numpy as np
import pandas as pd
import pytest
import studykit

from analysis.errors import AnalysisError
from analysis.report.build import build_report
from analysis.report.power_results import pilot_power, read_power, simulation_document, write_power
from experiment.app.cli import main as run_cli


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    return studykit.make_study(tmp_path_factory.mktemp("power-report"), n_participants=5)


def _copy(study, tmp_path, name="DATA"):
    data = tmp_path / name
    shutil.copytree(study.data, data, ignore=shutil.ignore_patterns("report", "power"))
    return data


def _section(text: str) -> str:
    return text.split('<section id="power">', 1)[1].split("</section>", 1)[0]


def test_a_pilot_power_document_becomes_the_reports_power_section(study, tmp_path):
    data = _copy(study, tmp_path)
    doc = pilot_power(data, [6, 10, 20], target=0.9)
    write_power(doc, data / "power")  # where `navstudy power DATA` writes it
    res = build_report(data, tmp_path / "out")
    assert res.power == data / "power" / "power.json"
    page = html.unescape(res.html.read_text(encoding="utf-8"))
    section = _section(page)
    assert str(data / "power" / "power.json") in section and "N for 0.9" in section
    assert "<th>N=5*</th>" in section  # the pilot's N among the sizes
    lam = next(e for e in doc["effects"] if (e["scenario"], e["metric"], e["test"]) ==
               ("power_grid", "lambda_min_info_mean", "anova"))
    row = section.split("Mean λ_min(P⁻¹): rm-ANOVA</td>", 1)[1].split("</tr>", 1)[0]
    cells = [c.split("</td>")[0] for c in row.split("<td>")[1:]]
    curve = lam["analytic"]["curve"]
    assert cells[:4] == [f"{curve[n]:.2f}" for n in ("5", "6", "10", "20")]
    assert cells[4] == str(lam["analytic"]["n_for_target"])
    assert cells[5].startswith(f"η²p {lam['observed']['partial_eta_sq']:.2f}, f {lam['observed']['cohens_f']:.2f}")
    assert section.count("data:image/png;base64,") == 1
    assert (tmp_path / "out" / "fig_power_curve.png").stat().st_size > 5000
    assert tmp_path / "out" / "fig_power_curve.svg" in res.figures
    tex = (tmp_path / "out" / "results.tex").read_text(encoding="utf-8")
    power_tex = tex.split(r"\subsection*{Power}", 1)[1]
    assert r"Analytic, from the observed effects" in power_tex and r"$\alpha = 0.05$" in power_tex
    assert r"$N = 5$*" in power_tex and r"$N$ for 0.9" in power_tex
    line = next(x for x in power_tex.splitlines() if x.startswith("Mean minimum eigenvalue of the information "
                                                                   "matrix: rm-ANOVA"))
    assert line.split(" & ")[1:5] == [f"{curve[n]:.2f}" for n in ("5", "6", "10", "20")]
    assert rf"$\eta_p^2 = {lam['observed']['partial_eta_sq']:.2f}$" in line and line.endswith(r"\\")
    assert "η" not in tex and "α" not in power_tex  # LaTeX without packages: no Unicode maths


def test_a_simulated_power_document_is_shown_with_its_monte_carlo_power(study, tmp_path):
    data = _copy(study, tmp_path)
    rng = np.random.default_rng(1)
    rows = [{"study": j, "scenario": "power_grid", "metric": "lambda_min_info_mean", "test": "anova", "a": "", "b": "",
             "p": float(rng.uniform(0, 0.1 if n > 6 else 1)), "effect": 0.1, "n": n}
            for n in (6, 10) for j in range(20)]
    doc = simulation_document(pd.DataFrame(rows), [], sizes=[6, 10], alpha=0.05, target=0.8, band="wilson",
                              source={"pool": {"size": 30, "seed": 7}, "studies": 20, "band": "wilson"})
    write_power(doc, data / "power")
    res = build_report(data, tmp_path / "out", draw=False)
    section = html.unescape(_section(res.html.read_text(encoding="utf-8")))
    assert "Monte-Carlo: 20 simulated studies of each size N, drawn from a pool of 30" in section
    powers = {p["n"]: p["power"] for p in doc["effects"][0]["monte_carlo"]["curve"]}
    need = doc["effects"][0]["monte_carlo"]["n_for_target"]
    assert f"<td>{powers[6]:.2f}</td><td>{powers[10]:.2f}</td><td>{need if need else '> 10'}</td>" in section
    assert "data:image" not in section  # drawn without figures
    assert r"\subsection*{Power}" in res.tex.read_text(encoding="utf-8")


def test_no_power_json_no_power_section(study, tmp_path):
    res = build_report(_copy(study, tmp_path), tmp_path / "out", draw=False)
    assert res.power is None
    assert 'id="power"' not in res.html.read_text(encoding="utf-8")
    assert "Power" not in res.tex.read_text(encoding="utf-8")


@pytest.mark.parametrize(("content", "says"), [
    ("{not json", "not a power document (not JSON: Expecting property name"),
    (json.dumps({"kind": "pilot", "alpha": 0.05, "target": 0.8, "sizes": [6]}), "the top level: 'effects' is a "
                                                                                 "required property"),
    ("EFFECT", "effects[0].analytic.curve.6: 1.7 is greater than the maximum of 1"),
    ("KIND", "kind: 'guess' is not one of ['pilot', 'simulation']"),
])
def test_a_damaged_power_json_stops_the_report_in_one_line(study, tmp_path, capsys, content, says):
    data = _copy(study, tmp_path)
    good = {"kind": "pilot", "alpha": 0.05, "target": 0.8, "sizes": [6], "source": {"n_participants": 5},
            "effects": [{"scenario": "power_grid", "metric": "m", "test": "anova", "a": "", "b": "", "observed": {},
                         "analytic": {"curve": {"6": 0.5}, "n_for_target": 9}, "monte_carlo": None}]}
    if content == "EFFECT":
        good["effects"][0]["analytic"]["curve"]["6"] = 1.7
        content = json.dumps(good)
    elif content == "KIND":
        content = json.dumps({**good, "kind": "guess"})
    else:
        assert read_power(data / "power") is None  # nothing there yet
    (data / "power").mkdir()
    (data / "power" / "power.json").write_text(content, encoding="utf-8")
    path = data / "power" / "power.json"
    with pytest.raises(AnalysisError) as err:
        build_report(data, tmp_path / "out", draw=False)
    assert str(err.value).startswith(f"{path}: ") and says in str(err.value) and "\n" not in str(err.value)
    assert not (tmp_path / "out" / "report.html").exists()  # checked before anything is written
    assert run_cli(["report", str(data), "--out", str(tmp_path / "out")]) == 2
    out = capsys.readouterr().err
    assert out.startswith(f"navstudy report: error: {path}: ") and out.count("\n") == 1
