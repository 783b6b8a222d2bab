"""A fake device process for the udp driver's tests: sends STATE datagrams to 127.0.0.1:PORT at 500 Hz.

python fake_udp_device.py PORT [drop=K] [swap=K] [silent_after=N] [malformed_after=N] [seconds=S]
  drop=K: every K-th datagram is not sent (lost); swap=K: every K-th pair is sent in reverse order;
  silent_after=N: stops sending after N datagrams (but stays alive); malformed_after=N: datagram N is
  cut to 17 bytes. The handle's y is seq × 1e-5 m, so the receiver can tell which datagram it used.
  Prints one line per received FORCE datagram count at exit: "forces N last fx fy fz".
"""
import socket
import sys
import time

from experiment.devices.udp import FORCE_FMT, pack_state


def main() -> None:
    port = int(sys.argv[1])
    opts = dict(a.split("=") for a in sys.argv[2:])
    drop, swap = int(opts.get("drop", 0)), int(opts.get("swap", 0))
    silent_after, malformed_after = int(opts.get("silent_after", -1)), int(opts.get("malformed_after", -1))
    seconds = float(opts.get("seconds", 30))
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setblocking(False)
    t0 = time.monotonic()
    seq, held, forces, last = 0, None, 0, (0.0, 0.0, 0.0)
    while time.monotonic() - t0 < seconds:
        if silent_after < 0 or seq < silent_after:
            data = pack_state(seq, time.monotonic(), (0.0, seq * 1e-5, 0.0), 0)
            if seq == malformed_after:
                data = data[:17]
            if drop and seq % drop == drop - 1:
                pass  # lost
            elif swap and seq % (2 * swap) == 0:
                held = data  # sent after the next one
            else:
                s.sendto(data, ("127.0.0.1", port))
                if held is not None:
                    s.sendto(held, ("127.0.0.1", port))
                    held = None
            seq += 1
        try:
            while True:
                got = s.recv(64)
                if len(got) == FORCE_FMT.size:
                    forces += 1
                    last = FORCE_FMT.unpack(got)[6:9]
        except (BlockingIOError, ConnectionRefusedError):
            pass
        time.sleep(0.002)
    print(f"forces {forces} last {last[0]} {last[1]} {last[2]}", flush=True)


if __name__ == "__main__":
    main()
