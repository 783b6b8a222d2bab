"""The one check of a pseudonym, used by every command and function that takes one.

A pseudonym names a participant in the registry, in every trial log and — as a folder name — in the data
folder (``DATA/trials/<pseudonym>/…``). So it must be a plain, short identifier: a letter, then letters,
digits or ``-``, at most 32 characters. That refuses names with spaces, paths (``../../X``, ``/tmp/X``,
``a/b``), hidden files, empty strings, control characters and a trailing newline, and the few names
Windows cannot use as a folder (``CON``, ``NUL``, ``COM1`` …), so a data folder copies anywhere.

:func:`validate_pseudonym` returns the pseudonym or raises
:class:`~participants.errors.ParticipantsError`; :func:`pseudonym_arg` is the same check as an
``argparse`` ``type=`` (for commands outside this package, e.g. ``navstudy trial --pseudonym``).
"""

from __future__ import annotations

import argparse
import re

from participants.errors import ParticipantsError

PSEUDONYM = re.compile(r"[A-Za-z][A-Za-z0-9-]{0,31}")
MAX_LENGTH = 32
#: Folder names Windows refuses whatever the extension (compared case-insensitively).
RESERVED = frozenset(
    {"con", "prn", "aux", "nul", *(f"com{i}" for i in range(1, 10)), *(f"lpt{i}" for i in range(1, 10))}
)
RULE = (
    f"use a letter then letters, digits or '-' (at most {MAX_LENGTH} characters), e.g. P03 — "
    "never a name, a path or a folder"
)


def validate_pseudonym(value: object, what: str = "pseudonym") -> str:
    """``value`` if it is a valid pseudonym, else a :class:`ParticipantsError` saying what is allowed.

    ``what`` names the value in the message (e.g. ``"--replaces"``).
    """
    if not isinstance(value, str) or PSEUDONYM.fullmatch(value) is None:
        raise ParticipantsError(f"{what} {value!r} is not valid: {RULE}")
    if value.lower() in RESERVED:
        raise ParticipantsError(f"{what} {value!r} is not valid: it is a reserved device name on Windows; {RULE}")
    return value


def pseudonym_arg(text: str) -> str:
    """:func:`validate_pseudonym` as an ``argparse`` ``type=``: a bad value is a usage error (exit 2)."""
    try:
        return validate_pseudonym(text)
    except ParticipantsError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
