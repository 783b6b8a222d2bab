"""A running station: the server, the session's screens, the live link to a trial, the ``web`` device.

How a live session uses it (``navstudy session P03 --device web``)::

    station = open_station(host, port)            # prints nothing; station.urls has the two addresses
    ui = station.ui(input_hint)                   # a participants.session.SessionUI: instructions, breaks
    device = station.device()                     # the web driver (or any other device, with the station
                                                  #   only showing the pages: --device omega6 --station)
    # per trial, around the live loop:
    with station.trial(TrialHeader.from_protocol(protocol, condition, plan_text)) as link:
        ... the loop, every step (see TrialLink) ...
    answers = station.ask_questionnaire(form, check)   # at the end
    station.close()
"""

from __future__ import annotations

import contextlib
import ipaddress
import math
import secrets
import socket
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from experiment.devices.mapping import DeviceConfig
from experiment.operators.model import Observation
from experiment.station.device import WebDevice
from experiment.station.flow import SessionFlow
from experiment.station.runner import ServerThread, bind
from experiment.station.server import StationCore, create_app
from experiment.station.views import TrialHeader, experimenter_view, participant_view


def is_loopback(host: str) -> bool:
    """Whether ``host`` serves this machine only (127.0.0.0/8, ::1, localhost)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class StationURLs:
    participant: str
    experimenter: str


class TrialLink:
    """What the live loop calls during one trial (made by :meth:`Station.trial`).

    Every control step, in this order::

        wall0 += link.checkpoint(on_pause=zero_force)   # blocks while paused; raises TrialAborted
        ... wait for the wall clock (wall0 + k·dt) ...
        obs = Observation.build(...)                    # as the trial loop builds it
        link.publish(obs, true_pose=state.q_true, lambda_min=λ_min(P⁻¹) of the last step)
        cmd = device.read(obs)
        ... advance ...
    """

    def __init__(self, station: Station, header: TrialHeader) -> None:
        self.header = header
        self._station = station
        self._core = station.core

    def show(self, obs: Observation) -> None:
        """The participant's view of ``obs`` (the web device calls this from ``read``)."""
        self._core.participant.set("live", participant_view(self.header, obs))

    def publish(self, obs: Observation, *, true_pose: np.ndarray | None = None, lambda_min: float = math.nan,
                real_tiles: np.ndarray | None = None) -> None:
        """Both pages' live state at this step; the experimenter's history gets a row every 0.1 s."""
        self.show(obs)
        if true_pose is None:
            return
        self._core.experimenter.set("live", experimenter_view(self.header, obs, true_pose, lambda_min, real_tiles))
        lam = float(lambda_min) if math.isfinite(lambda_min) else None
        q, qh = true_pose, obs.estimated_pose
        self._core.history.add(obs.t, [round(obs.t, 3), round(float(q[0]), 3), round(float(q[1]), 3),
                                       round(float(qh[0]), 3), round(float(qh[1]), 3),
                                       None if lam is None else round(lam, 4)])

    def checkpoint(self, on_pause: Callable[[], None] | None = None) -> float:
        """0.0 while running; blocks while paused and returns the seconds spent paused; raises
        :class:`~experiment.devices.base.TrialAborted` when the experimenter aborts."""
        return self._core.flow.checkpoint(on_pause)


class ScreensUI:
    """The session's screens on the two pages — a ``participants.session.SessionUI``. Instructions get the
    input hint appended (what to steer with)."""

    def __init__(self, flow: SessionFlow, input_hint: str = "") -> None:
        self._flow = flow
        self.input_hint = input_hint

    def instructions(self, title: str, text: str) -> None:
        self._flow.instructions(title, text)

    def wait_for_experimenter(self, message: str) -> None:
        if self.input_hint:
            self._flow.instructions("Your input", self.input_hint)
        self._flow.wait_for_experimenter(message)

    def break_screen(self, seconds: float, message: str) -> None:
        self._flow.break_screen(seconds, message)

    def progress(self, done: int, total: int, message: str) -> None:
        self._flow.progress(done, total, message)

    def notice(self, message: str) -> None:
        self._flow.notice(message)


class Station:
    """The server running in this process, and the session state it shows (module docstring)."""

    def __init__(self, host: str, port: int, experimenter_token: str, participant_token: str | None,
                 send_hz: float = 60.0) -> None:
        self.host = host
        self.experimenter_token = experimenter_token
        self.participant_token = participant_token
        self.core = StationCore.create(send_hz)
        self._trial = 0
        self._link: TrialLink | None = None
        app = create_app(self.core, experimenter_token=experimenter_token, participant_token=participant_token)
        self._server = ServerThread(app, bind(host, port))
        self._server.start()

    @property
    def port(self) -> int:
        return self._server.port

    @property
    def flow(self) -> SessionFlow:
        return self.core.flow

    @property
    def urls(self) -> StationURLs:
        host = self.host
        if host in ("0.0.0.0", "::", ""):
            host = socket.gethostname()
        if ":" in host:
            host = f"[{host}]"
        base = f"http://{host}:{self.port}"
        p = f"{base}/participant" + (f"?token={self.participant_token}" if self.participant_token else "")
        return StationURLs(p, f"{base}/experimenter?token={self.experimenter_token}")

    def ui(self, input_hint: str = "") -> ScreensUI:
        return ScreensUI(self.core.flow, input_hint)

    def device(self, config: DeviceConfig | None = None, stale_after: float = 0.25) -> WebDevice:
        """The ``web`` input device reading this station's participant page; ``config`` is the protocol's
        ``[device]`` section (:func:`experiment.devices.mapping.device_config`), its mapping the handle's."""
        return WebDevice(self.core.inputs, self._show, config=config, stale_after=stale_after,
                         status=self.core.flow.device_state)

    def _show(self, obs: Observation) -> None:
        if self._link is not None:
            self._link.show(obs)

    @contextlib.contextmanager
    def trial(self, header: TrialHeader) -> Iterator[TrialLink]:
        """The pages follow one trial while the block runs (the trial screen; pause and abort apply)."""
        self._trial += 1
        self.core.history.reset(self._trial)
        self.core.participant.set("live", None)
        self.core.experimenter.set("live", None)
        self.core.inputs.take_finish()  # a finish pressed before the trial does not end it
        self._link = TrialLink(self, header)
        self.core.flow.trial_started()
        text = "Please wait for the experimenter."
        try:
            yield self._link
        except BaseException:
            text = "The trial was stopped. Please wait for the experimenter."
            raise
        finally:
            self._link = None
            self.core.flow.trial_ended(text)

    def ask_questionnaire(self, form: dict, check: Callable[[dict], str | None]) -> dict:
        """Show the questionnaire on the participant's page; block until ``check`` accepts the answers."""
        return self.core.flow.questionnaire(form, check)

    def close(self) -> None:
        self.core.closed = True
        self.core.flow.close()
        self._server.stop()

    def __enter__(self) -> Station:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_station(host: str = "127.0.0.1", port: int = 0, token: str | None = None,
                 participant_token: str | bool | None = None, send_hz: float = 60.0) -> Station:
    """Start serving the two pages on ``host``:``port`` (0 = a free port) and return the station.

    ``token`` is the experimenter's (always required; a fresh random one if None). The participant's
    page needs a token of its own when ``host`` is not loopback (``participant_token=None``: a fresh one
    then), or whenever ``participant_token`` is given (True: a fresh one).
    """
    if participant_token is None:
        participant_token = not is_loopback(host)
    if participant_token is True:
        participant_token = secrets.token_urlsafe(16)
    elif participant_token is False:
        participant_token = None
    return Station(host, int(port), token or secrets.token_urlsafe(16), participant_token, send_hz)
