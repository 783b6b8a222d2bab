"""The live station: the participant's page and the experimenter's page, served by this process.

* :mod:`.server` — the Starlette app (pages, static files, two WebSockets, tokens);
* :mod:`.runner` — uvicorn in a thread (port 0 = a free port);
* :mod:`.hub` — the newest state of each page (latest only) and the experimenter's trial history;
* :mod:`.views` — what each page is sent, built from the loop's data (the participant's from the
  Observation only: never the real robot, λ_min or the condition);
* :mod:`.flow` — the session's screens, pause/resume/abort, the participant's connection;
* :mod:`.device` and :mod:`.mapping` — the ``web`` input device and its input → u_h mapping;
* :mod:`.station` — :func:`open_station`, :class:`Station`, :class:`TrialLink` (the live loop's hook);
* :mod:`.demo` — a simulated trial paced to the wall clock, to look at the pages;
* ``static/`` — the pages, their scripts and style sheet (package data; nothing from a CDN).
"""

from experiment.devices.base import TrialAborted
from experiment.station.flow import StationClosedError
from experiment.station.station import Station, TrialLink, open_station
from experiment.station.views import PARTICIPANT_KEYS, TrialHeader

__all__ = ["PARTICIPANT_KEYS", "Station", "StationClosedError", "TrialAborted", "TrialHeader", "TrialLink",
           "open_station"]
