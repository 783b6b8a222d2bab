"""The server over real HTTP and WebSockets on 127.0.0.1: tokens, origins, static files, latest-only sending."""

from __future__ import annotations

import json
import urllib.error
import urllib.request

import pytest
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from experiment.errors import UserError
from experiment.station import open_station
from experiment.station.runner import bind
from experiment.station.server import REFUSED


def _get(url: str) -> tuple[int, str]:
    try:
        with urllib.request.urlopen(url, timeout=5) as r:
            return r.status, r.read().decode()
    except urllib.error.HTTPError as e:
        return e.code, e.read().decode()


def _ws(station, path: str, token: str | None = None, origin: str | None = None):
    q = f"?token={token}" if token else ""
    return connect(f"ws://127.0.0.1:{station.port}{path}{q}", origin=origin, open_timeout=5)


@pytest.fixture
def guarded():
    """Served as beyond localhost would be (every page needs its token), but bound to 127.0.0.1."""
    st = open_station("127.0.0.1", 0, token="exp-token", participant_token="part-token")
    yield st
    st.close()


def test_without_the_token_every_page_and_socket_is_refused(guarded):
    base = f"http://127.0.0.1:{guarded.port}"
    assert guarded.urls.participant == f"{base}/participant?token=part-token"
    assert guarded.urls.experimenter == f"{base}/experimenter?token=exp-token"
    for url in (f"{base}/participant", f"{base}/participant?token=wrong", f"{base}/experimenter",
                f"{base}/experimenter?token=part-token", f"{base}/?token=nope"):
        assert _get(url) == (403, REFUSED), url
    status, html = _get(guarded.urls.participant)
    assert status == 200 and "participant.js" in html
    status, html = _get(guarded.urls.experimenter)
    assert status == 200 and "experimenter.js" in html
    for path, token in (("/ws/participant", None), ("/ws/participant", "exp-token"), ("/ws/experimenter", None),
                        ("/ws/experimenter", "part-token")):
        with pytest.raises(InvalidStatus) as err:
            _ws(guarded, path, token)
        assert err.value.response.status_code == 403, (path, token)
    with _ws(guarded, "/ws/participant", "part-token") as ws:
        assert "flow" in json.loads(ws.recv(timeout=5))["state"]


def test_on_localhost_the_participant_needs_no_token_but_the_experimenter_does(station):
    assert station.participant_token is None and "token=" not in station.urls.participant
    base = f"http://127.0.0.1:{station.port}"
    assert _get(f"{base}/participant")[0] == 200
    assert _get(f"{base}/experimenter")[0] == 403
    assert _get(station.urls.experimenter)[0] == 200
    status, js = _get(f"{base}/static/scene.js")
    assert status == 200 and "export class SceneView" in js  # package data, served locally (no CDN)


def test_a_socket_from_another_site_is_refused(station):
    with pytest.raises(InvalidStatus):
        _ws(station, "/ws/participant", origin="http://evil.example")
    with _ws(station, "/ws/participant", origin=f"http://127.0.0.1:{station.port}") as ws:
        ws.recv(timeout=5)


def test_sockets_get_only_the_newest_state(station):
    flow = station.flow
    with _ws(station, "/ws/experimenter", station.experimenter_token) as ws:
        first = json.loads(ws.recv(timeout=5))
        assert first["state"]["flow"]["participant"]["connected"] is False
        with _ws(station, "/ws/participant"):
            for i in range(500):
                flow.notice(f"note {i}")  # 500 changes between two sends
            msgs = [json.loads(ws.recv(timeout=5)) for _ in range(5)]
    last = msgs[-1]["state"]["flow"]
    assert last["participant"]["connected"] is True
    assert last["notices"][-1] == "note 499" and len(last["notices"]) == 30  # bounded, newest kept


def test_a_port_in_use_is_one_message():
    sock = bind("127.0.0.1", 0)
    try:
        with pytest.raises(UserError, match=r"cannot serve on 127\.0\.0\.1:\d+: .*choose another --port"):
            bind("127.0.0.1", sock.getsockname()[1])
    finally:
        sock.close()
