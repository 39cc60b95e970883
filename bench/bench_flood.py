"""A flood of strangers on the service's listening port must not delay the fix (issue 18.2).

The bundled sample streamed at --speed to `companion run` (udpin), once alone and once while
another process sends garbage datagrams from --sources source ports at --rate datagrams/s to the
same port. Printed: the IMU time from the rest's onset to the confirmed EKF origin in both runs
and their difference (target: under 1 s of IMU time), and what the flooder sent. Before the link
locked to its autopilot's address, 50,000 datagrams from 50,000 ports moved the origin from 42.8
to 78.7 s of IMU time.

    .venv/bin/python bench/bench_flood.py [--speed 20] [--rate 5000] [--sources 2000]
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import textwrap
import threading
import time
import tomllib
from pathlib import Path

from companion.config import parse_config
from companion.pipeline import FixUpdate
from companion.service.inject import InjectEvent
from companion.service.run import run_service

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "sitl_replay" / "data" / "sample_nav.tlog"

FLOODER = textwrap.dedent("""
    import socket, sys, time
    port, rate, sources = int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(sources)]
    junk = bytes([0xFD, 9, 0, 0, 0, 1, 1, 0, 0, 0]) + b"garbage!!"
    sent, t0 = 0, time.monotonic()
    while True:
        for s in socks:
            s.sendto(junk, ("127.0.0.1", port))
            sent += 1
            ahead = sent / rate - (time.monotonic() - t0)
            if ahead > 0:
                time.sleep(ahead)
""")


def origin_after_rest_s(port: int, speed: float, flood: tuple[float, int] | None) -> tuple[float, float, int]:
    """(origin confirmed, IMU s after the rest's onset; the service's CPU s; the final fix's
    samples). max_sigma_m 20 km: the sample's fix then is valid at once and the origin goes out by
    origin_wait_s, a fixed IMU time (at 5 km its 1-sigma hovers at the limit, and a handful of
    samples more or less move the crossing by a minute)."""
    doc = tomllib.loads((REPO / "configs" / "sample.toml").read_text())
    doc["inject"]["max_sigma_m"] = 20000.0
    doc["mavlink"] = {"url": f"udpin:127.0.0.1:{port}", "imu_rate_hz": 50.0}
    doc["zenoh"] = {"enabled": False}
    cfg = parse_config(doc)
    events: list = []
    stop = threading.Event()
    service = threading.Thread(target=run_service, args=(cfg,),
                               kwargs={"stop": stop, "observer": events.append})
    service.start()
    flooder = None
    cpu0 = time.process_time()
    try:
        time.sleep(1.0)
        if flood is not None:
            flooder = subprocess.Popen([sys.executable, "-c", FLOODER, str(port), str(flood[0]),
                                        str(flood[1])])
        subprocess.run([sys.executable, "-m", "sitl_replay", "stream", str(SAMPLE), "--url",
                        f"udpout:127.0.0.1:{port}", "--speed", str(speed)], check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=900)  # fmt: skip
    finally:
        if flooder is not None:
            flooder.kill()
            flooder.wait()
        stop.set()
        service.join(10.0)
    cpu = time.process_time() - cpu0
    truth = json.loads(SAMPLE.with_name("sample_nav.truth.json").read_text())
    rest_s = next(p["t_start_s"] for p in truth["phases"] if p["kind"] == "stationary")
    confirmed = [e.time_s for e in events if isinstance(e, InjectEvent)
                 and (e.action, e.outcome) == ("origin", "confirmed")]  # fmt: skip
    finals = [e.fix.samples for e in events if isinstance(e, FixUpdate) and e.final]
    return (confirmed[0] - rest_s if confirmed else math.inf), cpu, max(finals, default=0)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--speed", type=float, default=20.0)
    p.add_argument("--rate", type=float, default=5000.0, help="garbage datagrams per second")
    p.add_argument("--sources", type=int, default=2000, help="source ports they come from")
    args = p.parse_args()
    quiet, cpu_quiet, n_quiet = origin_after_rest_s(_free_udp_port(), args.speed, None)
    flood = (args.rate, args.sources)
    flooded, cpu_flooded, n_flooded = origin_after_rest_s(_free_udp_port(), args.speed, flood)
    print(f"origin confirmed, IMU s after the rest's onset: alone {quiet:.1f}, under a flood of "
          f"{args.rate:g} datagrams/s from {args.sources} ports {flooded:.1f}: "
          f"{flooded - quiet:+.1f} s (target under 1 s)")
    print(f"samples in the rest's final fix: alone {n_quiet}, flooded {n_flooded}")
    print(f"this process's CPU (the service, s): alone {cpu_quiet:.1f}, flooded {cpu_flooded:.1f}")
    return 0 if flooded - quiet < 1.0 else 1


def _free_udp_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


if __name__ == "__main__":
    sys.exit(main())
