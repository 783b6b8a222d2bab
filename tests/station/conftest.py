"""Fixtures for the station tests: a station on 127.0.0.1 (a free port), short protocols, and a headless
Chromium driven by Playwright (the distribution's /usr/bin/chromium; never a downloaded browser)."""

from __future__ import annotations

import os

import pytest
from stationkit import Background, short_protocol, wait_until  # noqa: F401 (the tests' helpers)

from experiment.protocol import load_protocol
from experiment.station import open_station

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]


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
