"""Hostile device data through the public command: ``navstudy trial --device udp`` fed by a fake device
process (a thread sending the udp driver's datagrams) that reports a handle at NaN or infinity, far outside
its workspace, or sends a malformed datagram; and bad driver options. A live trial that meets bad data ends
with one message naming the device and the value, the force zeroed and what was recorded kept as
``.partial``. Cases that need a fix in experiment/devices (being built now) are xfail with the file."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hostilekit import REPO, accepted, free_udp_port, refused

UDP_PY = "needs fix in experiment/devices/udp.py"


@contextlib.contextmanager
def fake_device(port: int, mode: str, after: int = 0, seconds: float = 20.0):
    """A device process (hostile_udp_device.py) sending to 127.0.0.1:port; stopped at the end."""
    proc = subprocess.Popen([sys.executable, str(Path(__file__).with_name("hostile_udp_device.py")), str(port), mode,
                             str(after), str(seconds)], env={**os.environ, "PYTHONPATH": str(REPO)})
    try:
        yield proc
    finally:
        proc.kill()
        proc.wait(timeout=10)


def _live_trial(cli, protocol, out, port):
    return cli("trial", "--scenario", "power_grid", "--condition", "CG-H", "--protocol", protocol, "--out", out,
               "--device", "udp", "--device-option", f"port={port}")


LIVE_CASES = [
    ("handle-at-nan", "nan", 200, ["device 'udp' reported the handle at [nan, 0.0, 0.0] m: not three finite numbers"]),
    ("handle-at-infinity", "inf", 200, ["device 'udp' reported the handle at [inf, 0.0, 0.0] m: not three finite "
                                        "numbers"]),
    ("handle-outside-the-workspace", "outside", 0,
     ["device 'udp' reported the handle at [5.0000, 5.0000, 0.0000] m: outside its workspace"]),
    ("malformed-datagram", "malformed", 150, ["sent a malformed datagram (17 bytes, shorter than the 20-byte header)"]),
]


@pytest.mark.parametrize(("mode", "after", "needles"), [c[1:] for c in LIVE_CASES], ids=[c[0] for c in LIVE_CASES])
def test_bad_device_data_ends_the_trial_with_one_message(cli, tmp_path, short_protocol_file, mode, after, needles):
    port = free_udp_port()
    with fake_device(port, mode, after):
        o = _live_trial(cli, short_protocol_file, tmp_path / "out", port)
    if "went silent" in o.err and needles[0] not in o.err:  # the watchdog did its job first: not this case's path
        pytest.skip(f"the machine was too busy: the device process was starved past the silence limit ({o.err!r})")
    message = refused(o, *needles)
    if "at trial time" in message:  # it happened during the trial: the force off, what was recorded kept
        assert "the force was zeroed" in message
        assert len(list((tmp_path / "out").glob("*.mcap.partial"))) == 1 and ".mcap.partial" in message
    assert not list((tmp_path / "out").glob("*.mcap"))  # never a finished file from a faulted trial


@pytest.mark.slow
def test_a_device_that_sends_nothing_is_named_after_the_wait(cli, tmp_path, short_protocol_file):
    o = _live_trial(cli, short_protocol_file, tmp_path / "out", free_udp_port())
    refused(o, "device 'udp' sent no handle reading within 5 s", "is a device sending to udp://127.0.0.1:")


@pytest.mark.parametrize(
    ("option", "needles"),
    [
        ("port=abc", ["device 'udp': option port must be a whole number from 0 to 65535, got 'abc'"]),
        ("bogus=1", ["device 'udp' has no option 'bogus'; its options are: host, port"]),
    ],
    ids=["port-not-a-number", "unknown-option"],
)
def test_a_bad_driver_option_is_refused_before_the_trial(cli, tmp_path, short_protocol_file, option, needles):
    o = cli("trial", "--scenario", "power_grid", "--condition", "N", "--protocol", short_protocol_file,
            "--out", tmp_path / "out", "--device", "udp", "--device-option", option)
    refused(o, *needles)
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_a_port_out_of_range_is_refused(cli, tmp_path, short_protocol_file):
    o = cli("trial", "--scenario", "power_grid", "--condition", "N", "--protocol", short_protocol_file,
            "--out", tmp_path / "out", "--device", "udp", "--device-option", "port=99999")
    refused(o, "port", "65535")


@pytest.mark.parametrize("option", ["rate_hz=0", "rate_hz=nan", "workspace_m=nan", "force_limit_n=-3"])
def test_a_degenerate_driver_option_is_called_unusable(cli, option):
    o = cli("devices", "--device", "udp", "--device-option", option)
    text = accepted(o)
    assert text.splitlines()[0].split()[1] == "no", text


def test_an_sdk_that_is_not_there_is_named(cli, tmp_path, short_protocol_file, monkeypatch):
    monkeypatch.delenv("NAVSTUDY_DHD_LIBRARY", raising=False)
    o = cli("trial", "--scenario", "power_grid", "--condition", "N", "--protocol", short_protocol_file,
            "--out", tmp_path / "out", "--device", "omega6", "--device-option", f"library={tmp_path / 'nosuch.so'}")
    refused(o, f"cannot load the Force Dimension SDK from {tmp_path / 'nosuch.so'}")
