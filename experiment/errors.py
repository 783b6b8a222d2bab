"""The errors a person can act on.

Every package has one base type whose message is the whole explanation (it names the file, the field or
the value, and what was expected): :class:`UserError` here, ``participants.errors.ParticipantsError`` and
``analysis.errors.AnalysisError``. The ``navstudy`` command (:mod:`experiment.app.cli`) prints any of them
as one line and exits with status 2, never with a traceback; no module imports the command to raise one.
"""

from __future__ import annotations


class UserError(Exception):
    """An error a person can act on: printed as one message, exit status 2, no traceback."""
