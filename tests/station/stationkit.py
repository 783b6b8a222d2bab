"""Helpers of the station tests (imported by name, so that another folder's conftest.py cannot shadow them):
short protocols, polling, a call in the background."""

from __future__ import annotations

import re
import threading
import time

from experiment.protocol import load_protocol, parse_protocol


def short_protocol(scenario: str = "power_grid", seconds: float = 3.0):
    """The shipped protocol of ``scenario`` with a time limit of ``seconds``."""
    p = load_protocol(scenario)
    text = re.sub(r"(?m)^time_limit_s\s*=.*$", f"time_limit_s = {seconds}", p.text)
    return parse_protocol(text, f"<{scenario}, {seconds} s>")


def wait_until(predicate, timeout: float = 10.0, what: str = "the condition"):
    """Poll ``predicate`` until it is truthy (returns its value); fail after ``timeout`` s."""
    end = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


class Background:
    """Runs ``fn`` in a thread; :meth:`result` joins and re-raises what it raised."""

    def __init__(self, fn, *args, **kwargs):
        self.value = self.error = None
        self.thread = threading.Thread(target=self._run, args=(fn, args, kwargs), daemon=True)
        self.thread.start()

    def _run(self, fn, args, kwargs):
        try:
            self.value = fn(*args, **kwargs)
        except BaseException as exc:  # handed to result()
            self.error = exc

    def result(self, timeout: float = 30.0):
        self.thread.join(timeout)
        assert not self.thread.is_alive(), "the background call did not finish"
        if self.error is not None:
            raise self.error
        return self.value
