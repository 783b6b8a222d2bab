"""A hostile device process for the udp driver: sends STATE datagrams at 500 Hz to 127.0.0.1:PORT.

python hostile_udp_device.py PORT MODE AFTER SECONDS
  MODE: nan / inf (the handle's x from datagram AFTER on), outside (the handle 5 m out, always),
  malformed (datagram AFTER cut to 17 bytes). Before AFTER the handle rests at (0, 0.01, 0).
A process of its own, so that a busy test process cannot make it fall silent.
"""

import socket
import sys
import time

from experiment.devices.udp import pack_state


def position(mode: str, seq: int, after: int) -> tuple[float, float, float]:
    if mode == "outside":
        return 5.0, 5.0, 0.0
    if mode in ("nan", "inf") and seq >= after:
        return float(mode), 0.0, 0.0
    return 0.0, 0.01, 0.0


def main() -> None:
    port, mode, after, seconds = int(sys.argv[1]), sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.setblocking(False)
        t0, seq = time.monotonic(), 0
        while time.monotonic() - t0 < seconds:
            data = pack_state(seq, time.monotonic(), position(mode, seq, after), 0)
            if mode == "malformed" and seq == after:
                data = data[:17]
            try:
                s.sendto(data, ("127.0.0.1", port))
                while True:
                    s.recv(64)
            except (BlockingIOError, ConnectionRefusedError):
                pass
            seq += 1
            time.sleep(0.002)


if __name__ == "__main__":
    main()
