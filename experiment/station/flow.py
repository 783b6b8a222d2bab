"""The session's flow as both pages see it: instructions, trial, break, questionnaire; pause and abort.

One :class:`SessionFlow` per station. The session thread calls the blocking screens
(:meth:`wait_for_experimenter`, :meth:`break_screen`, :meth:`questionnaire`) and, during a trial, the
loop calls :meth:`checkpoint` every step. The server's threads call the commands (:meth:`command` from
the experimenter's page; :meth:`participant_connected`, :meth:`participant_ready`,
:meth:`submit_answers` from the participant's). Every change republishes the ``flow`` part of both
pages' latest state.

Pausing: the trial is paused while any reason holds — ``"experimenter"`` (the pause button; the resume
button clears it) or ``"participant"`` (no participant page connected; reconnecting clears it). A trial
that starts with no participant page open starts paused.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable

from experiment.devices.base import TrialAborted
from experiment.station.hub import Latest

PARTICIPANT_PAUSE_TEXT = {
    "experimenter": "The experimenter has paused the trial.",
    "participant": "The connection to this screen was lost; the trial is paused until it is back.",
}
EXPERIMENTER_PAUSE_TEXT = {
    "experimenter": "paused by the experimenter",
    "participant": "paused: the participant's page is not connected",
}


class StationClosedError(Exception):
    """The station was closed while a screen was waiting."""


class SessionFlow:
    """Phases, waits and pauses, published into the two pages' latest state (module docstring)."""

    def __init__(self, participant: Latest, experimenter: Latest) -> None:
        self._p, self._e = participant, experimenter
        self._cond = threading.Condition()
        self.phase = "waiting"
        self._screen: dict = {"title": "Welcome", "text": "Please wait: the experimenter will start the session."}
        self._pages: list[dict] = []
        self._reasons: set[str] = set()
        self._abort = False
        self._closed = False
        self._waiting: str | None = None
        self._continued = False
        self._connections = 0
        self._ready = False
        self._answers: dict | None = None
        self._form_error = ""
        self._notices: deque[str] = deque(maxlen=30)
        self._progress = ""
        self._device: dict = {"name": "", "state": "", "ok": True}
        self._trial_running = False
        self._publish()

    # ---------------------------------------------------------------------------------------- publishing
    def _publish(self) -> None:
        """Both pages' ``flow`` part from the current state (call with the condition held or in __init__)."""
        reasons = sorted(self._reasons) if self._trial_running else []
        self._p.set("flow", {
            "phase": self.phase,
            "screen": self._screen,
            "paused": bool(reasons),
            "pause_text": " ".join(PARTICIPANT_PAUSE_TEXT[r] for r in reasons),
            "form_error": self._form_error,
        })
        self._e.set("flow", {
            "phase": self.phase,
            "screen": self._screen if self.phase != "questionnaire" else {"title": "Questionnaire"},
            "paused": bool(reasons),
            "pause_text": "; ".join(EXPERIMENTER_PAUSE_TEXT[r] for r in reasons),
            "participant": {"connected": self._connections > 0, "connections": self._connections,
                            "ready": self._ready},
            "device": dict(self._device),
            "waiting": self._waiting,
            "progress": self._progress,
            "notices": list(self._notices),
        })

    def _set(self, **changes: object) -> None:
        with self._cond:
            for k, v in changes.items():
                setattr(self, k, v)
            self._publish()
            self._cond.notify_all()

    # ------------------------------------------------------------------------------- screens (blocking)
    def instructions(self, title: str, text: str) -> None:
        """Show an instruction page; consecutive ones stack up until the next wait (scenario, then trial)."""
        with self._cond:
            if self.phase != "instructions":
                self._pages = []
                self._ready = False
            self._pages.append({"title": str(title), "text": str(text)})
            self.phase = "instructions"
            self._screen = {"pages": list(self._pages)}
            self._publish()

    def _wait(self, done: Callable[[], bool], timeout: float | None = None) -> bool:
        """Wait (condition held) until ``done()``; False on timeout. Raises StationClosedError."""
        end = None if timeout is None else time.monotonic() + timeout
        while not done():
            if self._closed:
                raise StationClosedError("the station was closed")
            left = 0.25 if end is None else min(0.25, end - time.monotonic())
            if left <= 0:
                return False
            self._cond.wait(left)
        return True

    def wait_for_experimenter(self, message: str) -> None:
        """Block until the experimenter presses Start (the message is shown on the experimenter's page)."""
        with self._cond:
            self._waiting, self._continued = str(message), False
            self._publish()
            try:
                self._wait(lambda: self._continued)
            finally:
                self._waiting = None
                self._publish()

    def break_screen(self, seconds: float, message: str) -> None:
        """A rest with a countdown on the participant's page; the experimenter's Start ends it early."""
        if seconds <= 0:
            return
        end = time.monotonic() + float(seconds)
        with self._cond:
            self.phase, self._continued = "break", False
            self._waiting = f"break: {message} — press Start to end it early"
            try:
                while (left := end - time.monotonic()) > 0 and not self._continued:
                    self._screen = {"title": "Break", "text": str(message), "seconds_left": int(left + 0.999)}
                    self._publish()
                    self._wait(lambda: self._continued, timeout=min(left, 1.0) if left > 0.05 else 0.05)
            finally:
                self._waiting = None
                self.phase = "waiting"
                self._screen = {"title": "Break over", "text": "Please wait for the next instructions."}
                self._publish()

    def questionnaire(self, form: dict, check: Callable[[dict], str | None]) -> dict:
        """Show ``form`` and block until the participant submits answers that ``check`` accepts (it
        returns None, or the message shown to the participant, who then answers again)."""
        with self._cond:
            self.phase, self._screen, self._form_error, self._answers = "questionnaire", dict(form), "", None
            self._publish()
            while True:
                self._wait(lambda: self._answers is not None)
                answers, self._answers = self._answers, None
                error = check(answers)
                if error is None:
                    self._form_error = ""
                    self.phase = "done"
                    self._screen = {"title": "Thank you", "text": "Your answers are stored. The session is over."}
                    self._publish()
                    return answers
                self._form_error = str(error)
                self._publish()

    def finish(self, title: str, text: str) -> None:
        """The last screen."""
        self._set(phase="done", _screen={"title": str(title), "text": str(text)})

    # ---------------------------------------------------------------------------------------- the trial
    def trial_started(self) -> None:
        with self._cond:
            self.phase, self._screen, self._abort = "trial", {}, False
            self._trial_running = True
            self._reasons.discard("experimenter")
            if self._connections == 0:
                self._reasons.add("participant")
            self._publish()

    def trial_ended(self, text: str) -> None:
        with self._cond:
            self._trial_running = False
            self._reasons.clear()
            self.phase = "waiting"
            self._screen = {"title": "The trial is over", "text": text}
            self._publish()

    @property
    def paused(self) -> bool:
        return self._trial_running and bool(self._reasons)

    def checkpoint(self, on_pause: Callable[[], None] | None = None) -> float:
        """Called by the loop each step: returns at once (0.0) when running; blocks while paused and
        returns the wall-clock seconds spent paused (the loop shifts its pacing by that much). Calls
        ``on_pause()`` once before blocking. Raises :class:`TrialAborted` when the experimenter aborts."""
        with self._cond:
            if self._abort:
                raise TrialAborted("the experimenter aborted the trial")
            if not self._reasons:
                return 0.0
        if on_pause is not None:
            on_pause()
        t0 = time.monotonic()
        with self._cond:
            self._wait(lambda: self._abort or not self._reasons)
            if self._abort:
                raise TrialAborted("the experimenter aborted the trial")
        return time.monotonic() - t0

    # -------------------------------------------------------------------------------- commands (server)
    def command(self, name: str) -> str | None:
        """An experimenter's button: "start", "pause", "resume" or "abort". Returns None, or why it was
        not applicable."""
        with self._cond:
            if name == "start":
                if self._waiting is None:
                    return "nothing is waiting to be started"
                self._continued = True
            elif name in ("pause", "resume", "abort"):
                if not self._trial_running:
                    return f"no trial is running to {name}"
                if name == "pause":
                    self._reasons.add("experimenter")
                elif name == "resume":
                    self._reasons.discard("experimenter")
                else:
                    self._abort = True
            else:
                return f"unknown command {name!r}"
            self._publish()
            self._cond.notify_all()
        return None

    def participant_connected(self, delta: int) -> None:
        """+1 when a participant page connects, −1 when it goes; none left pauses a running trial."""
        with self._cond:
            self._connections = max(0, self._connections + delta)
            if self._connections == 0:
                self._reasons.add("participant")
                self._ready = False
            else:
                self._reasons.discard("participant")
            self._publish()
            self._cond.notify_all()

    def participant_ready(self) -> None:
        self._set(_ready=True)

    def submit_answers(self, answers: dict) -> None:
        with self._cond:
            if self.phase == "questionnaire":
                self._answers = answers
                self._cond.notify_all()

    # ---------------------------------------------------------------------------- experimenter's notes
    def notice(self, message: str) -> None:
        with self._cond:
            self._notices.append(str(message))
            self._publish()

    def progress(self, done: int, total: int, message: str) -> None:
        self._set(_progress=f"{done} of {total} trials complete — {message}")

    def device_state(self, name: str, state: str, ok: bool = True) -> None:
        with self._cond:
            new = {"name": str(name), "state": str(state), "ok": bool(ok)}
            if new != self._device:
                self._device = new
                self._publish()

    def close(self) -> None:
        self._set(_closed=True)
