"""The paper's published results (analysis/report/paper_results.toml), the comparison with a study's, and the
report's section "Against the paper"."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analysis.report.paper import VERDICTS, compare, compare_one, load_paper_tests
from analysis.stats.summary import report_dict

PAPER = Path("/work/shared/reference/000_0c324a56169b881e.txt")
CONDITIONS = ["N", "CG-N", "CG-V", "CG-H"]


def test_seven_tests_in_the_papers_order_with_the_printed_numbers():
    tests = load_paper_tests()
    assert [t.id for t in tests] == ["1-time", "1-lambda", "1-rating", "2-time", "2-lambda", "2-tiles", "2-rating"]
    for t in tests:
        # the fields agree with the result as printed (the paper's "1,080" is a decimal comma)
        m = re.fullmatch(r"F\((\d+|1,080),\s*([\d.]+)\) = ([\d.]+), p ([=<>]) ([\d.]+)", t.printed)
        assert m, t.printed
        assert float(m.group(1).replace(",", ".")) == t.df1 and float(m.group(2)) == t.df2
        assert float(m.group(3)) == t.F and m.group(4) == t.p_relation and float(m.group(5)) == t.p
        assert t.significant == (t.p_relation in "<=" and t.p <= 0.05)
        assert bool(t.direction) == t.significant
        for hi, lo in t.claims:
            assert hi in CONDITIONS and lo in CONDITIONS and hi != lo
    assert [t.F for t in tests] == [8.143, 51.989, 13.410, 1.657, 110.361, 9.974, 1.048]


@pytest.mark.skipif(not PAPER.is_file(), reason="the paper's text is not on this machine")
def test_every_quote_is_verbatim_in_the_paper():
    text = re.sub(r"\s+", " ", PAPER.read_text(encoding="utf-8"))
    for t in load_paper_tests():
        for q in (t.quote, t.direction_quote):
            q = re.sub(r"\s*\((Sec\. VI|Fig\. 5 caption)\)\s*", " (...) ", q)
            for part in (p.strip().rstrip(",").strip() for p in q.split("(...)")):
                assert not part or re.sub(r"\s+", " ", part) in text, (t.id, part[:80])
        assert t.printed.replace(" ", "") in text.replace(" ", "").replace("$", ""), t.id


def _rep(means: dict[str, float], sd: float, n: int = 10, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    person = rng.normal(0.0, 1.0, n)
    rows = [{"participant": f"P{i}", "condition": c, "y": means[c] + person[i] + rng.normal(0.0, sd)}
            for i in range(n) for c in CONDITIONS]
    return report_dict(pd.DataFrame(rows), dv="y", within="condition", subject="participant", levels=CONDITIONS)


def test_verdicts_follow_significance_and_the_stated_differences():
    time_test = load_paper_tests()[0]  # significant; N > CG-V, N > CG-H
    slow_n = compare_one(time_test, _rep({"N": 3.0, "CG-N": 2.5, "CG-V": 1.0, "CG-H": 1.0}, 0.3))
    assert slow_n.verdict == "replicated" and slow_n.p < 0.05 and all(ok for _, ok in slow_n.holds)
    fast_n = compare_one(time_test, _rep({"N": 0.0, "CG-N": 2.5, "CG-V": 3.0, "CG-H": 3.0}, 0.3))
    assert fast_n.verdict == "significant, another direction" and [ok for _, ok in fast_n.holds] == [False, False]
    weak = compare_one(time_test, _rep({"N": 0.3, "CG-N": 0.0, "CG-V": 0.0, "CG-H": 0.0}, 3.0, seed=4))
    assert weak.p >= 0.05 and weak.verdict in ("same direction, not significant", "not replicated")
    null_test = load_paper_tests()[3]  # #2 completion time, n.s.
    assert compare_one(null_test, _rep(dict.fromkeys(CONDITIONS, 0.0), 1.0)).verdict == "replicated (no effect)"
    assert compare_one(null_test, _rep({"N": 3.0, "CG-N": 0, "CG-V": 0, "CG-H": 0}, 0.3)).verdict == \
        "not replicated (an effect)"
    # every trial at the limit but one
    rows = [{"participant": f"P{i}", "condition": c, "y": 1.0 - (0.2 if (i, c) == (0, "N") else 0.0)}
            for i in range(10) for c in CONDITIONS]
    ceiling = report_dict(pd.DataFrame(rows), dv="y", within="condition", subject="participant", levels=CONDITIONS)
    flat = compare_one(null_test, ceiling)
    assert flat.verdict == "inconclusive (no variance)" and "no variance in CG-N, CG-V, CG-H" in flat.study_text()
    missing = compare_one(null_test, {"error": "every trial ran into the time limit"})
    assert missing.verdict == "not computed" and "time limit" in missing.study_text()
    assert {c.verdict for c in compare({})} == {"not computed"} and set(VERDICTS) >= {slow_n.verdict, weak.verdict}


def test_the_report_has_the_section_against_the_paper(tmp_path):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "analysis"))
    import studykit

    from analysis.report.build import build_report

    st = studykit.make_study(tmp_path, n_participants=4)
    res = build_report(st.data, tmp_path / "out", draw=False)
    html = res.html.read_text(encoding="utf-8")
    assert '<section id="against-the-paper"><h2>Against the paper</h2>' in html
    section = html.split('id="against-the-paper"', 1)[1].split("</section>", 1)[0]
    assert section.count("<tr>") == 1 + 7  # the header and the seven tests
    for t in load_paper_tests():
        assert t.printed.replace(">", "&gt;").replace("<", "&lt;") in section
    doc = json.loads(res.results_json.read_text(encoding="utf-8"))
    rows = doc["against_the_paper"]
    assert [r["id"] for r in rows] == [t.id for t in load_paper_tests()]
    assert all(r["verdict"] in VERDICTS for r in rows)
    lam = next(r for r in rows if r["id"] == "1-lambda")
    assert lam["F"] == pytest.approx(doc["scenarios"]["power_grid"]["lambda_min_info_mean"]["anova"]["F"])
