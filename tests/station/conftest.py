"""Fixtures for the station tests: a station on 127.0.0.1 (a free port), short protocols, and a headless
Chromium driven by Playwright (the distribution's /usr/bin/chromium; never a downloaded browser)."""

from __future__ import annotations

import os
import re
import threading
import time

import pytest

from experiment.protocol import load_protocol, parse_protocol
from experiment.station import open_station

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]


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


@pytest.fixture(scope="session")
def warm():
    """One controller step of each scenario and condition, so that compiling the numba kernels (seconds,
    holding the interpreter) happens before a page is watching, not in the middle of a test."""
    import numpy as np

    from experiment.control.conditions import CONDITIONS, get_condition
    from experiment.control.controller import Controller
    from experiment.world.plant import advance, initial_state

    for scenario in ("power_grid", "infrastructure_monitoring"):
        p = load_protocol(scenario)
        ctrl = Controller(p.controller)
        for c in CONDITIONS:
            state = initial_state(ctrl, p.plant)
            advance(ctrl, p.plant, state, np.zeros(2), get_condition(c), np.random.default_rng(0))


@pytest.fixture
def station(warm):
    st = open_station("127.0.0.1", 0)
    yield st
    st.close()


@pytest.fixture(scope="session")
def browser():
    if not os.access(CHROMIUM, os.X_OK):
        pytest.skip(f"no {CHROMIUM} on this machine (apt-get install -y chromium) to run the station's pages in")
    sync_api = pytest.importorskip("playwright.sync_api", reason="the test extra's playwright is not installed")
    with sync_api.sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture
def pages(browser):
    """new(url) opens a page (collecting its script errors); every page is closed after the test."""
    opened, errors = [], []

    def new(url: str, init_script: str | None = None, size=(900, 700)):
        ctx = browser.new_context(viewport={"width": size[0], "height": size[1]})
        page = ctx.new_page()
        page.on("pageerror", lambda e: errors.append(str(e)))
        if init_script:
            page.add_init_script(init_script)
        page.goto(url)
        opened.append(ctx)
        return page

    new.errors = errors
    yield new
    for ctx in opened:
        ctx.close()
    assert not errors, f"script errors on the pages: {errors}"
