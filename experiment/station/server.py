"""The station's web application (Starlette): two pages, their static files, two WebSockets.

Routes:

* ``GET /participant`` and ``GET /experimenter`` — the pages (``static/*.html``, package data);
  ``GET /`` redirects to the participant's page;
* ``GET /static/…`` — the pages' scripts and style sheet (no data in them, so no token);
* ``WS /ws/participant`` — the participant's live state out, the browser input in;
* ``WS /ws/experimenter`` — the experimenter's live state (and the trial's history) out, the buttons in.

Access: the experimenter's page and socket always need ``?token=<experimenter token>``; the participant's
need ``?token=<participant token>`` when the station is served beyond localhost (``participant_token``
given). A missing or wrong token gets 403 (the socket is refused before it opens). A WebSocket whose
``Origin`` is another site is refused too, so a page elsewhere in the lab's browser cannot drive the robot.

Each socket has its own send loop at ``send_hz`` (≥ 60 Hz): every tick it sends the newest state (see
:mod:`experiment.station.hub`); a slow client makes the loop wait on the socket and skip states, never
queue them. Of several participant pages the newest one steers; the others are told they are on standby.
"""

from __future__ import annotations

import asyncio
import itertools
import json
import secrets
from dataclasses import dataclass, field
from importlib import resources
from urllib.parse import urlsplit

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import HTMLResponse, PlainTextResponse, RedirectResponse, Response
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from experiment.station.device import InputState
from experiment.station.flow import SessionFlow
from experiment.station.hub import History, Latest

_STATIC = "experiment.station.static"
_HEADERS = {
    "Cache-Control": "no-store",
    "Referrer-Policy": "no-referrer",  # the token is in the address
    "X-Frame-Options": "DENY",
    "Content-Security-Policy": "default-src 'self'; connect-src 'self'; img-src 'self' data:; "
                               "frame-ancestors 'none'",
}
REFUSED = "This page needs the token that navstudy printed in its address."


@dataclass
class StationCore:
    """Everything the server and the session share."""

    participant: Latest
    experimenter: Latest
    history: History
    flow: SessionFlow
    inputs: InputState
    send_hz: float = 60.0
    closed: bool = False
    _active: list[int] = field(default_factory=list)  # participant connections, newest last

    @classmethod
    def create(cls, send_hz: float = 60.0) -> StationCore:
        p, e = Latest(flow=None, live=None), Latest(flow=None, live=None)
        return cls(p, e, History(("t", "x", "y", "x_est", "y_est", "lambda_min")), SessionFlow(p, e),
                   InputState(), send_hz)


def token_ok(given: str | None, expected: str | None) -> bool:
    """True when no token is expected, or ``given`` is it (constant-time comparison)."""
    if expected is None:
        return True
    return given is not None and secrets.compare_digest(given.encode(), expected.encode())


def _same_origin(ws: WebSocket) -> bool:
    origin = ws.headers.get("origin")
    return origin is None or urlsplit(origin).netloc == ws.headers.get("host", "")


def _page(name: str) -> Response:
    html = resources.files(_STATIC).joinpath(name).read_text(encoding="utf-8")
    return HTMLResponse(html, headers=_HEADERS)


async def _send_loop(ws: WebSocket, core: StationCore, latest: Latest, extra, history: History | None) -> None:
    """Send the newest state every 1/send_hz s until the socket or the station closes."""
    loop = asyncio.get_running_loop()
    period = 1.0 / core.send_hz
    next_t = loop.time()
    trial, n = -1, 0
    while not core.closed:
        _, text = latest.text()
        parts = [f'"state":{text}']
        more = extra()
        if more:
            parts.append(f'"you":{json.dumps(more, separators=(",", ":"))}')
        if history is not None:
            cur, start, rows = history.since(trial, n)
            if rows or cur != trial:
                parts.append('"history":' + json.dumps({"trial": cur, "from": start, "columns": history.columns,
                                                        "rows": rows}, separators=(",", ":")))
            trial, n = cur, start + len(rows)
        await ws.send_text("{" + ",".join(parts) + "}")
        next_t += period
        delay = next_t - loop.time()
        if delay < -period:  # fell behind by more than a tick (a slow client): skip, never catch up in a burst
            next_t, delay = loop.time(), 0.0
        await asyncio.sleep(max(delay, 0.0))
    await ws.close(code=1001)


async def _receive(ws: WebSocket):
    """The next JSON object from the socket (None for anything that is not one)."""
    text = await ws.receive_text()
    try:
        msg = json.loads(text)
    except ValueError:
        return None
    return msg if isinstance(msg, dict) else None


def _participant_message(core: StationCore, msg: dict) -> None:
    """What the steering participant page sent: input, finish, ready, or the questionnaire's answers."""
    kind = msg.get("type")
    if kind == "input":
        core.inputs.update(msg.get("x", 0.0), msg.get("y", 0.0), str(msg.get("source", "")))
    elif kind == "finish":
        core.inputs.request_finish()
    elif kind == "ready":
        core.flow.participant_ready()
    elif kind == "answers" and isinstance(msg.get("answers"), dict):
        core.flow.submit_answers(msg["answers"])


@dataclass
class _Handlers:
    """The routes' handlers over one :class:`StationCore` and its tokens."""

    core: StationCore
    experimenter_token: str
    participant_token: str | None
    ids: itertools.count = field(default_factory=lambda: itertools.count(1))

    def _allowed(self, request: Request | WebSocket, token: str | None) -> bool:
        return token_ok(request.query_params.get("token"), token)

    async def index(self, request: Request) -> Response:
        query = f"?{request.url.query}" if request.url.query else ""
        return RedirectResponse(f"/participant{query}", status_code=307)

    async def participant_page(self, request: Request) -> Response:
        if not self._allowed(request, self.participant_token):
            return PlainTextResponse(REFUSED, status_code=403, headers=_HEADERS)
        return _page("participant.html")

    async def experimenter_page(self, request: Request) -> Response:
        if not self._allowed(request, self.experimenter_token):
            return PlainTextResponse(REFUSED, status_code=403, headers=_HEADERS)
        return _page("experimenter.html")

    async def participant_ws(self, ws: WebSocket) -> None:
        core = self.core
        if not (self._allowed(ws, self.participant_token) and _same_origin(ws)):
            await ws.close(code=1008)
            return
        await ws.accept()
        me = next(self.ids)
        core._active.append(me)
        core.flow.participant_connected(+1)
        sender = asyncio.create_task(_send_loop(ws, core, core.participant,
                                                lambda: {"active": core._active[-1:] == [me]}, None))
        try:
            while True:
                msg = await _receive(ws)
                if msg is not None and core._active[-1:] == [me]:  # only the newest page steers
                    _participant_message(core, msg)
        except WebSocketDisconnect:
            pass
        finally:
            sender.cancel()
            core._active.remove(me)
            if not core._active:
                core.inputs.clear()
            core.flow.participant_connected(-1)

    async def experimenter_ws(self, ws: WebSocket) -> None:
        core = self.core
        if not (self._allowed(ws, self.experimenter_token) and _same_origin(ws)):
            await ws.close(code=1008)
            return
        await ws.accept()
        reply: dict = {}
        sender = asyncio.create_task(_send_loop(ws, core, core.experimenter, lambda: reply, core.history))
        try:
            while True:
                msg = await _receive(ws)
                if msg is not None and msg.get("type") == "command":
                    error = core.flow.command(str(msg.get("name", "")))
                    reply.clear()
                    reply.update({"command": str(msg.get("name", "")), "error": error, "seq": msg.get("seq")})
        except WebSocketDisconnect:
            pass
        finally:
            sender.cancel()


def create_app(core: StationCore, *, experimenter_token: str, participant_token: str | None = None) -> Starlette:
    """The station's ASGI app (module docstring)."""
    h = _Handlers(core, experimenter_token, participant_token)
    routes = [
        Route("/", h.index),
        Route("/participant", h.participant_page),
        Route("/experimenter", h.experimenter_page),
        Mount("/static", StaticFiles(packages=[("experiment.station", "static")]), name="static"),
        WebSocketRoute("/ws/participant", h.participant_ws),
        WebSocketRoute("/ws/experimenter", h.experimenter_ws),
    ]
    return Starlette(routes=routes)
