"""The HTML report page: ``templates/report.html.j2`` rendered by jinja2 with autoescaping on (every
value of :class:`~analysis.report.text.PageText` is text, escaped by the template)."""

from __future__ import annotations

from jinja2 import Environment, PackageLoader, StrictUndefined

from analysis.report.text import PageText


def html_environment() -> Environment:
    """The templates of ``analysis/report/templates``, HTML-escaped, an undefined name an error."""
    return Environment(
        loader=PackageLoader("analysis.report", "templates"),
        autoescape=True,
        undefined=StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
    )


def render_page(page: PageText) -> str:
    """report.html: the whole page as one string."""
    return html_environment().get_template("report.html.j2").render(page=page)
