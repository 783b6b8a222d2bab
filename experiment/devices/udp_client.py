"""Reference device for navstudy's ``udp`` driver (datagram format: experiment/devices/udp.py).

Copy it, replace read_handle() and apply_force() with your device, run it next to ``navstudy session ...
--device udp``:  python -m experiment.devices.udp_client [HOST] [PORT]. Standard library only.
"""
import math
import socket
import struct
import sys
import time

FMT = struct.Struct("<4sBBHId3dI")  # magic, version, type, flags, seq, time; x y z (or fx fy fz); buttons (or ack)


def read_handle(t):  # your device here: position (m, device frame: x to you, y right, z up) and buttons
    return (0.0, 0.03 * math.sin(0.4 * t), 0.0), 0


def apply_force(f):  # your device here: render f (N, device frame); (0, 0, 0) switches it off
    pass


def main(host="127.0.0.1", port=47800, rate_hz=250.0):
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setblocking(False)
    seq, t0, heard = 0, time.monotonic(), 0.0
    while True:
        now = time.monotonic()
        pos, buttons = read_handle(now - t0)
        try:
            sock.sendto(FMT.pack(b"NVSD", 1, 1, 0, seq, now, *pos, buttons), (host, int(port)))
            while True:
                data = sock.recv(64)
                if len(data) == FMT.size and data[:6] == b"NVSD\x01\x02":  # FORCE
                    apply_force(FMT.unpack(data)[6:9])
                    heard = now
        except (BlockingIOError, ConnectionRefusedError):
            pass
        if now - heard > 0.1:  # navstudy silent (or closing): force off
            apply_force((0.0, 0.0, 0.0))
        seq = (seq + 1) & 0xFFFFFFFF
        time.sleep(max(0.0, 1.0 / rate_hz - (time.monotonic() - now)))


if __name__ == "__main__":
    main(*sys.argv[1:3])
