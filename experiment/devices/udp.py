"""The ``udp`` driver: a handle served by another process (a ROS 2 node, CHAI3D, a C++ haptics loop).

navstudy listens on ``host:port`` (default 127.0.0.1:47800); the device process sends its handle state
there and gets the force back at the address it sent from. Every datagram is little-endian and starts
with the same 20-byte header::

    offset  size  type     field
    0       4     bytes    magic  b"NVSD"
    4       1     uint8    version 1
    5       1     uint8    type: 1 STATE (device → navstudy), 2 FORCE (navstudy → device),
                                 3 HEARTBEAT (either way), 4 BYE (either way: closing, force off)
    6       2     uint16   flags (0; reserved)
    8       4     uint32   seq: +1 per datagram sent by that side (wraps at 2³²)
    12      8     float64  time: the sender's monotonic clock, s

    STATE  (48 bytes): header, then x, y, z float64 (handle position, m, device frame), buttons uint32
    FORCE  (48 bytes): header, then fx, fy, fz float64 (N, device frame), ack uint32 (newest STATE seq seen)
    HEARTBEAT, BYE (20 bytes): the header alone

navstudy sends a FORCE datagram every tick of its device thread (``rate_hz``, default 500 Hz): that is
its heartbeat; a device that hears nothing for 100 ms must switch its force off (the reference client
:mod:`experiment.devices.udp_client` does). A device should send STATE at its own rate, or HEARTBEAT when
the handle has not moved; silence longer than ``[device] silence_timeout_ms`` trips the watchdog.
Datagrams older than the newest one (by seq) are dropped — counted as reordered — and gaps in seq are
counted as lost; both counts are logged with the loop's timing. The first well-formed datagram fixes
the peer; datagrams from elsewhere are ignored (counted). A malformed datagram from the peer, or its
BYE, is a device fault: the trial ends, naming the device and the bytes.
"""

from __future__ import annotations

import contextlib
import socket
import struct
import time
from collections.abc import Mapping

from experiment.devices.base import DeviceError, HandleState, Probe

MAGIC = b"NVSD"
VERSION = 1
STATE, FORCE, HEARTBEAT, BYE = 1, 2, 3, 4
HEADER = struct.Struct("<4sBBHId")
STATE_FMT = struct.Struct("<4sBBHId3dI")
FORCE_FMT = struct.Struct("<4sBBHId3dI")
DEFAULT_HOST, DEFAULT_PORT = "127.0.0.1", 47800
OPTIONS = {"host": "address to listen on (default 127.0.0.1)", "port": "UDP port (default 47800)",
           "rate_hz": "device-thread rate (default 500)", "workspace_m": "half-extent of the workspace (default 0.08)",
           "force_limit_n": "the device's own force limit (default 12)"}


def pack_state(seq: int, t: float, position, buttons: int = 0) -> bytes:
    return STATE_FMT.pack(MAGIC, VERSION, STATE, 0, seq & 0xFFFFFFFF, t, *position, buttons)


def pack_force(seq: int, t: float, force, ack: int) -> bytes:
    return FORCE_FMT.pack(MAGIC, VERSION, FORCE, 0, seq & 0xFFFFFFFF, t, *force, ack & 0xFFFFFFFF)


def pack_header(kind: int, seq: int, t: float) -> bytes:
    return HEADER.pack(MAGIC, VERSION, kind, 0, seq & 0xFFFFFFFF, t)


def unpack(data: bytes) -> tuple[int, int, float, tuple]:
    """(type, seq, time, payload) of a datagram; ValueError naming what is wrong with a malformed one."""
    if len(data) < HEADER.size:
        raise ValueError(f"{len(data)} bytes, shorter than the {HEADER.size}-byte header")
    magic, version, kind, _flags, seq, t = HEADER.unpack_from(data)
    if magic != MAGIC or version != VERSION:
        raise ValueError(f"starts {data[:5]!r}, not the magic {MAGIC!r} with version {VERSION}")
    sizes = {STATE: STATE_FMT.size, FORCE: FORCE_FMT.size, HEARTBEAT: HEADER.size, BYE: HEADER.size}
    if kind not in sizes:
        raise ValueError(f"unknown type {kind}")
    if len(data) != sizes[kind]:
        raise ValueError(f"type {kind} with {len(data)} bytes, expected {sizes[kind]}")
    payload = STATE_FMT.unpack(data)[6:] if kind in (STATE, FORCE) else ()
    return kind, seq, t, payload


def newer(seq: int, than: int) -> int:
    """How far ``seq`` is ahead of ``than`` modulo 2³² (≤ 0: not newer)."""
    d = (seq - than) & 0xFFFFFFFF
    return d if d < 0x80000000 else d - 0x100000000


def _option(opts: Mapping[str, str], key: str, default: float, low: float, high: float, *,
            whole: bool = False) -> float:
    """The option ``key`` as a finite number in [low, high] (a whole one if ``whole``), or a DeviceError."""
    text = opts.get(key)
    if text is None:
        return default
    try:
        value = int(text) if whole else float(text)
    except ValueError:
        value = None
    if value is None or value != value or not low <= value <= high:  # value != value: NaN
        kind = "a whole number" if whole else "a number"
        raise DeviceError(f"device 'udp': option {key} must be {kind} from {low:g} to {high:g}, got {text!r}")
    return float(value)


class UdpDriver:
    """navstudy's end of the UDP bridge (module docstring)."""

    name = "udp"

    def __init__(self, options: Mapping[str, str] | None = None):
        opts = dict(options or {})
        unknown = sorted(set(opts) - set(OPTIONS))
        if unknown:
            raise DeviceError(f"device 'udp' has no option {unknown[0]!r}; its options are: {', '.join(OPTIONS)}")
        self.host = opts.get("host", DEFAULT_HOST)
        self.port = int(_option(opts, "port", DEFAULT_PORT, 0, 65535, whole=True))
        self.rate_hz = _option(opts, "rate_hz", 500.0, 1.0, 10_000.0)
        half = _option(opts, "workspace_m", 0.08, 1e-3, 10.0)
        self.force_limit_n = _option(opts, "force_limit_n", 12.0, 0.01, 100.0)
        self.workspace = (half, half, half)
        self.waiting_for = f"is a device sending to udp://{self.host}:{self.port}?"
        self._sock: socket.socket | None = None
        self._peer = None
        self._last_seq: int | None = None
        self._last_state: HandleState | None = None
        self._seq = 0
        self._counts = {"udp_received": 0, "udp_lost": 0, "udp_reordered": 0, "udp_foreign": 0}

    @classmethod
    def probe(cls, options: Mapping[str, str] | None = None) -> Probe:
        try:
            drv = cls(options)
        except DeviceError as exc:
            return Probe(False, str(exc))
        try:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                s.bind((drv.host, drv.port))
        except OSError as exc:
            return Probe(False, f"cannot listen on udp://{drv.host}:{drv.port}: {exc.strerror or exc}")
        return Probe(True, f"udp://{drv.host}:{drv.port} is free: a device process may send to it")

    def open(self) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind((self.host, self.port))
        except OSError as exc:
            s.close()
            raise DeviceError(f"device 'udp' cannot listen on udp://{self.host}:{self.port}: "
                              f"{exc.strerror or exc}") from None
        s.setblocking(False)
        self._sock = s

    def _accept(self, data: bytes, addr) -> HandleState | None:
        if self._peer is None:
            try:
                unpack(data)
            except ValueError:
                self._counts["udp_foreign"] += 1
                return None
            self._peer = addr
        elif addr != self._peer:
            self._counts["udp_foreign"] += 1
            return None
        try:
            kind, seq, t, payload = unpack(data)
        except ValueError as exc:
            raise DeviceError(f"{addr[0]}:{addr[1]} sent a malformed datagram ({exc}): {data[:48].hex()}") from None
        if kind == BYE:
            raise DeviceError(f"{addr[0]}:{addr[1]} said BYE (the device process is closing)")
        if kind != STATE:  # a heartbeat keeps the link alive: the newest state again
            return self._last_state
        self._counts["udp_received"] += 1
        if self._last_seq is not None:
            ahead = newer(seq, self._last_seq)
            if ahead <= 0:
                self._counts["udp_reordered"] += 1
                return None
            self._counts["udp_lost"] += ahead - 1
        self._last_seq = seq
        x, y, z, buttons = payload
        self._last_state = HandleState((x, y, z), int(buttons), float(t))
        return self._last_state

    def read(self) -> HandleState | None:
        if self._sock is None:
            raise DeviceError("not open")
        newest = None
        for _ in range(256):  # everything that arrived since the last tick, newest kept
            try:
                data, addr = self._sock.recvfrom(256)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:  # an ICMP error from an earlier send: the peer is not there yet
                continue
            got = self._accept(data, addr)
            if got is not None:
                newest = got
        return newest

    def render(self, force: tuple[float, float, float]) -> None:
        if self._sock is None or self._peer is None:
            return
        self._send(pack_force(self._seq, time.monotonic(), force, self._last_seq or 0))

    def _send(self, data: bytes) -> None:
        self._seq = (self._seq + 1) & 0xFFFFFFFF
        with contextlib.suppress(BlockingIOError, ConnectionRefusedError):  # a full buffer, a gone peer: its
            self._sock.sendto(data, self._peer)  # own watchdog switches its force off

    def stats(self) -> dict[str, int]:
        return dict(self._counts)

    def close(self) -> None:
        if self._sock is None:
            return
        try:
            if self._peer is not None:
                self._send(pack_force(self._seq, time.monotonic(), (0.0, 0.0, 0.0), self._last_seq or 0))
                self._send(pack_header(BYE, self._seq, time.monotonic()))
        finally:
            self._sock.close()
            self._sock = None
