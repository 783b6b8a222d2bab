"""The report's templates: package data, HTML escaped by the template, LaTeX escaped by its filter."""

from __future__ import annotations

from importlib import resources

from analysis.report.latex import TexMetric, TexScenario, latex_environment, tex
from analysis.report.page import html_environment
from analysis.report.text import Image, anchor, table


def test_the_templates_are_package_data():
    folder = resources.files("analysis.report") / "templates"
    names = {p.name for p in folder.iterdir()}
    assert {"report.html.j2", "metric.html.j2", "notes.html.j2", "macros.html.j2", "report.css"} <= names
    assert "results.tex.j2" in names


def test_a_table_is_escaped_and_marks_significant_rows():
    macros = html_environment().get_template("macros.html.j2").module
    got = str(macros.table(table(["a<b", "p"], [["<script>x</script>", "1 & 2"], ["N", "'q'"]], [True, False])))
    assert got == (
        "<table><thead><tr><th>a&lt;b</th><th>p</th></tr></thead><tbody>"
        '<tr class="sig"><td>&lt;script&gt;x&lt;/script&gt;</td><td>1 &amp; 2</td></tr>'
        "<tr><td>N</td><td>&#39;q&#39;</td></tr></tbody></table>"
    )
    fig = str(macros.figure(Image('a "quoted" <alt>', "iVBORw0KGgo=")))
    assert fig == '<figure><img alt="a &#34;quoted&#34; &lt;alt&gt;" src="data:image/png;base64,iVBORw0KGgo="></figure>'


def test_anchor_ids_are_letters_digits_and_dashes():
    assert anchor("infrastructure_monitoring") == "infrastructure-monitoring"
    assert anchor('a"b <c>') == "a-b--c-"


def test_latex_text_is_escaped_and_paragraphs_are_separated():
    assert tex(r"50% of x_y & {z} #1 $ ~ ^ \ — – − ÷") == (
        r"50\% of x\_y \& \{z\} \#1 \$ \textasciitilde{} \^{} \textbackslash{} --- -- -- /"
    )
    scenario = TexScenario("T_1 & co", [TexMetric("Tile difference", {"error": "50% of x_y"})], [("CG-H", 3), ("N", 1)])
    got = latex_environment().get_template("results.tex.j2").render(scenarios=[scenario], notice="SIM — pilot")
    assert got == (
        "% navstudy report: every test as APA text (paste into a LaTeX document; no packages needed)\n"
        "% SIM — pilot\n"
        "\\noindent\\textbf{SIM --- pilot}\n"
        "\n"
        "\\subsection*{T\\_1 \\& co}\n"
        "\\paragraph{Tile difference.} Not computed: 50\\% of x\\_y\n"
        "\n"
        "\\paragraph{Preferred condition.} Of 4 participants: CG-H 3, N 1.\n"
        "\n"
    )
