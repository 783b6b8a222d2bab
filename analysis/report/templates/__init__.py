"""The study report's templates (jinja2) and style sheet, package data read by :mod:`analysis.report.page`
and :mod:`analysis.report.latex`."""
