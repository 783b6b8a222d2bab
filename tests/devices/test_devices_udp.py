"""The udp driver on 127.0.0.1: the datagram format, a fake device process losing and reordering
datagrams, a silent peer and a malformed datagram (the watchdog fires, the force goes to zero), and a
trial with the reference client as the device."""

import re
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from devicekit import fake_udp_device, free_port, short

from experiment.devices.base import DeviceFaultError
from experiment.devices.live import LiveDevice
from experiment.devices.mapping import DeviceConfig
from experiment.devices.udp import BYE, HEADER, STATE_FMT, UdpDriver, newer, pack_force, pack_header, pack_state, unpack
from experiment.log import format as lf
from experiment.log.reader import read_trial
from experiment.operators.model import Observation
from experiment.trial import run_trial

OBS = Observation.build(0.0, 0.05, np.zeros(3), np.zeros(2), np.zeros((4, 2)))


def test_datagrams_round_trip_and_malformed_ones_say_what_is_wrong():
    kind, seq, t, payload = unpack(pack_state(7, 1.5, (0.01, -0.02, 0.03), 5))
    assert (kind, seq, t, payload) == (1, 7, 1.5, (0.01, -0.02, 0.03, 5))
    kind, seq, t, payload = unpack(pack_force(2**32 + 3, 2.0, (1.0, 2.0, 3.0), 9))
    assert (kind, seq, payload) == (2, 3, (1.0, 2.0, 3.0, 9))
    assert unpack(pack_header(BYE, 1, 0.0))[0] == BYE and STATE_FMT.size == 48 and HEADER.size == 20
    good = pack_state(1, 0.0, (0.0, 0.0, 0.0))
    for bad, says in ((good[:17], "shorter than the 20-byte header"), (b"XXXX" + good[4:], "not the magic"),
                      (good[:4] + b"\x02" + good[5:], "not the magic"),
                      (good[:5] + b"\x09" + good[6:], "unknown type 9"),
                      (good + b"\x00", "type 1 with 49 bytes, expected 48")):
        with pytest.raises(ValueError, match=says):
            unpack(bad)
    assert newer(0, 2**32 - 1) == 1 and newer(5, 3) == 2 and newer(3, 5) == -2 and newer(4, 4) == 0


def live(port, cfg=None):
    return LiveDevice(UdpDriver({"port": str(port)}), cfg or DeviceConfig(ramp_in_s=0.0))


def steps(dev, seconds, out):
    """A control loop at 50 Hz for ``seconds``: the positions it saw, the fault that stopped it."""
    end = time.monotonic() + seconds
    dev.read(OBS)
    try:
        while time.monotonic() < end:
            cmd = dev.read(OBS)
            out.append(dev.thread.state.position[1])
            dev.render_force(np.array([2.0, 0.0]) if cmd is not None else np.zeros(2))
            time.sleep(0.02)
    except DeviceFaultError as exc:
        out.append(exc)


def test_lost_and_reordered_datagrams_are_counted_and_only_the_newest_state_is_used():
    port = free_port()
    proc = fake_udp_device(port, "drop=5", "swap=7", "seconds=3")
    dev = live(port)
    seen = []
    try:
        steps(dev, 1.0, seen)
        stats = dev.driver.stats()
    finally:
        dev.close()
    out, _ = proc.communicate(timeout=10)
    assert not any(isinstance(s, Exception) for s in seen), seen
    assert seen == sorted(seen) and seen[-1] > seen[0]  # never went back to an older datagram
    assert stats["udp_lost"] > 10 and stats["udp_reordered"] > 3 and stats["udp_foreign"] == 0
    forces, last = out.split()[1], [float(x) for x in out.split()[3:6]]
    assert int(forces) > 100  # the force came back, every tick
    assert last == [0.0, 0.0, 0.0]  # and the last one, at close, was zero


@pytest.mark.parametrize(("args", "says"), [
    (("silent_after=150",), r"device 'udp' went silent: nothing for \d+ ms \(limit 80 ms\)"),
    (("malformed_after=150",), r"device 'udp' could not be read: 127.0.0.1:\d+ sent a malformed datagram "
                               r"\(17 bytes, shorter than the 20-byte header\): 4e565344"),
])
def test_a_silent_peer_or_a_malformed_datagram_trips_the_watchdog_and_zeroes_the_force(args, says):
    port = free_port()
    proc = fake_udp_device(port, *args, "seconds=2")
    dev = live(port, DeviceConfig(ramp_in_s=0.0, stall_timeout_ms=90.0))
    seen = []
    try:
        steps(dev, 1.8, seen)
        zero_after_fault = dev.thread.rendered
    finally:
        dev.close()
    out, _ = proc.communicate(timeout=10)
    assert isinstance(seen[-1], DeviceFaultError), seen[-3:]
    assert seen[-1].kind == "device_fault" and re.search(says, str(seen[-1])), str(seen[-1])
    assert zero_after_fault == (0.0, 0.0, 0.0)
    assert [float(x) for x in out.split()[3:6]] == [0.0, 0.0, 0.0]


def test_datagrams_from_another_address_are_ignored():
    port = free_port()
    proc = fake_udp_device(port, "seconds=2")
    dev = live(port)
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stray:
            for _ in range(20):
                stray.sendto(b"garbage", ("127.0.0.1", port))
                stray.sendto(pack_state(0, 0.0, (0.5, 0.5, 0.5)), ("127.0.0.1", port))  # outside the workspace
                time.sleep(0.01)
        seen = []
        steps(dev, 0.3, seen)
        assert not any(isinstance(s, Exception) for s in seen)
        assert dev.driver.stats()["udp_foreign"] == 40
    finally:
        dev.close()
        proc.kill()
        proc.wait()


def test_a_port_in_use_is_reported_by_probe_and_open():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        probe = UdpDriver.probe({"port": str(port)})
        assert not probe.available and f"cannot listen on udp://127.0.0.1:{port}" in probe.detail
        with pytest.raises(Exception, match="cannot listen on"):
            UdpDriver({"port": str(port)}).open()
    assert UdpDriver.probe({"port": str(port)}).available
    with pytest.raises(Exception, match="device 'udp' has no option 'prt'; its options are: host, port"):
        UdpDriver({"prt": "1"})


def test_a_cg_h_trial_with_the_reference_client_as_the_device(tmp_path):
    port = free_port()
    client = subprocess.Popen([sys.executable, "-m", "experiment.devices.udp_client", "127.0.0.1", str(port)])
    try:
        dev = LiveDevice(UdpDriver({"port": str(port)}), DeviceConfig(ramp_in_s=0.2))
        res = run_trial(short("power_grid", 2.0), "CG-H", 2, dev, out=tmp_path / "t.mcap")
    finally:
        client.kill()
        client.wait()
    assert res.outcome["ended_by"] == "time_limit"
    log = read_trial(res.path)
    cmds = [p for _, p in log.messages[lf.TOPIC_OPERATOR_COMMAND]]
    assert {c["device"] for c in cmds} == {"udp"} and max(abs(c["u_h"][0]) for c in cmds) > 0.01
    timing = [p for _, p in log.messages[lf.TOPIC_LIVE_TIMING]]
    assert timing[-1]["device_udp_received"] > 100 and timing[-1]["device_rate_hz"] == 500.0
