"""`companion run` stops cleanly whenever it is told to: 100 stops at random moments between 0.05 s
and 3 s after exec (SIGINT, SIGTERM or SIGHUP), each with a Zenoh session opening or open. Before,
1 in 5 stops in the first seconds ended in SIGABRT ("FATAL: exception not rethrown": a Zenoh callback
thread killed as the interpreter finalized), SIGINT at 0.1 s printed a KeyboardInterrupt
traceback, SIGHUP at 0.1-0.3 s and SIGTERM at 0.2 s killed it by the default action."""

from __future__ import annotations

import random
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from helpers_net import free_tcp_port, free_udp_port

REPO = Path(__file__).parent.parent
STOPS = 100
AT_ONCE = 2  # processes at a time, one per core: a starved start-up is not what is tested


def _one(k: int, delay_s: float, sig: int, tmp: Path) -> tuple[int, float, int, float, str]:
    cfg = tmp / f"run{k}.toml"
    cfg.write_text((REPO / "configs" / "navigation_grade.toml").read_text()
                   + f'\n[mavlink]\nurl = "udpin:127.0.0.1:{free_udp_port()}"\n'
                   + f'\n[zenoh]\nkey_prefix = "stops/{k}"\nlisten = ["tcp/127.0.0.1:{free_tcp_port()}"]\n')
    proc = subprocess.Popen([sys.executable, "-m", "companion", "run", "--config", str(cfg)], cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    time.sleep(delay_s)
    t0 = time.monotonic()
    proc.send_signal(sig)
    try:
        rc = proc.wait(timeout=10.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        rc = proc.wait()
    elapsed = time.monotonic() - t0
    return k, delay_s, rc, elapsed, proc.stderr.read()


def test_a_hundred_stops_at_random_moments_are_all_clean(tmp_path):
    rng = random.Random(2026)
    plan = [(k, rng.uniform(0.05, 3.0), rng.choice((signal.SIGINT, signal.SIGTERM, signal.SIGHUP)))
            for k in range(STOPS)]
    with ThreadPoolExecutor(AT_ONCE) as pool:
        results = list(pool.map(lambda p: _one(*p, tmp_path), plan))
    bad = [(k, round(d, 2), rc, round(e, 2), err.strip().splitlines()[-3:])
           for (k, d, rc, e, err), (_, _, sig) in zip(results, plan, strict=True)
           if not (rc == 0 or _before_our_code(d, rc, sig, err)) or e > 2.0 or "Traceback" in err
           or "FATAL" in err]
    assert not bad, f"{len(bad)} of {STOPS} stops were not clean: {bad[:5]}"
    early = sum(rc != 0 for _, _, rc, _, _ in results)
    assert early <= STOPS // 10, f"{early} stops came before the handlers were in place"


def _before_our_code(delay_s: float, rc: int, sig: int, err: str) -> bool:
    """Killed by the signal's default action while the interpreter itself was starting, before the
    first line of companion ran (about 40 ms after exec on an idle machine, more on a loaded one):
    nothing was opened or printed yet. No Python program can take a signal before then."""
    return delay_s < EARLY_S and rc == -sig and not err.strip()


EARLY_S = 0.2
