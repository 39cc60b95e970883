"""A lossy UDP relay on loopback for live tests: vehicle side <-> relay <-> service, each direction
degraded independently (drops or Gilbert-Elliott bursts, repeats, pairwise reorders), seeded.
"""

from __future__ import annotations

import selectors
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from sitl_replay.degrade import GilbertElliott

Address = tuple[str, int]
# How long the loop waits in select before it looks at stop() and at held datagrams.
POLL_S = 0.05
# At most this many datagrams are read from one socket per wake-up (the other side gets its turn).
READ_BURST = 256
MAX_DATAGRAM = 65535


@dataclass
class LaneCounters:
    """What one direction did. forwarded counts datagrams sent on (repeats included); delayed,
    datagrams held back to go after the next one; errors, sends or reads the OS refused and
    replies that came before any vehicle-side peer (nowhere to send them)."""

    received: int = 0
    forwarded: int = 0
    dropped: int = 0
    repeated: int = 0
    delayed: int = 0
    errors: int = 0
    blacked_out: int = 0


@dataclass(frozen=True)
class Blackout:
    """The link goes dead both ways for duration_s (wall seconds) when the first service-to-vehicle
    datagram for which trigger(datagram) is true passes: that datagram and everything after it is
    dropped until then (a radio fade exactly as a command leaves). Once per relay."""

    trigger: Callable[[bytes], bool]
    duration_s: float


class _Lane:
    """One direction's fault model. Three uniforms per datagram (loss, repeat, delay) whatever
    happens, so the decisions are a fixed function of the datagram's index for a given seed."""

    def __init__(
        self,
        drop: float,
        repeat: float,
        delay: float,
        bursty: tuple[float, float] | None,
        rng: np.random.Generator,
    ) -> None:
        self.drop, self.repeat, self.delay, self.rng = drop, repeat, delay, rng
        self.chain = GilbertElliott(*bursty, rng) if bursty is not None else None
        self.held: list[bytes] | None = None
        self.held_since_s = 0.0
        self.counters = LaneCounters()

    def admit(self, data: bytes, now_s: float) -> list[bytes]:
        """The datagrams to send now for one that arrived (possibly none, possibly three)."""
        c = self.counters
        c.received += 1
        u_loss, u_repeat, u_delay = self.rng.random(3).tolist()
        lost = self.chain.lost(u_loss) if self.chain is not None else u_loss < self.drop
        if lost:
            c.dropped += 1
            return []
        copies = [data, data] if u_repeat < self.repeat else [data]
        c.repeated += len(copies) - 1
        if self.held is not None:
            out, self.held = copies + self.held, None
            return out
        if u_delay < self.delay:
            self.held, self.held_since_s = copies, now_s
            c.delayed += 1
            return []
        return copies

    def overdue(self, now_s: float, hold_max_s: float) -> list[bytes]:
        """A held datagram whose follower did not come within hold_max_s, released alone."""
        if self.held is None or now_s - self.held_since_s < hold_max_s:
            return []
        out, self.held = self.held, None
        return out


def _check(value: float, label: str) -> float:
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"{label} must be in [0, 1], got {value}")
    return float(value)


class LossyRelay:
    """UDP relay listen <-> forward with seeded faults in each direction ('up': vehicle to service,
    'down': service to vehicle), same parameters, independent random streams.

    drop: loss probability per datagram (ignored when bursty=(mean_loss, mean_burst) is given:
    Gilbert-Elliott loss as in sitl_replay.degrade); repeat: probability of sending twice;
    delay: probability of holding a datagram and sending it right after the next one (a reorder;
    released alone after hold_max_s if no next one comes). Sockets are bound on construction
    (listen port 0 picks a free one: see listen_address); start() runs the thread, stop() ends
    it within a second; also a context manager. blackout: see Blackout.
    """

    def __init__(
        self,
        listen: Address,
        forward: Address,
        drop: float = 0.03,
        repeat: float = 0.01,
        delay: float = 0.01,
        seed: int = 0,
        bursty: tuple[float, float] | None = None,
        hold_max_s: float = 0.5,
        blackout: Blackout | None = None,
    ) -> None:
        rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2)]
        args = (_check(drop, "drop"), _check(repeat, "repeat"), _check(delay, "delay"), bursty)
        self.up, self.down = _Lane(*args, rngs[0]), _Lane(*args, rngs[1])
        self.forward = forward
        self.hold_max_s = float(hold_max_s)
        self.vehicle_peer: Address | None = None
        self.blackout = blackout
        self.blackout_until_s: float | None = None  # set when it triggered
        self._vehicle_sock = self._bound(listen)
        self._service_sock = self._bound((listen[0], 0))
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None

    @staticmethod
    def _bound(address: Address) -> socket.socket:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind(address)
        except OSError:
            sock.close()
            raise
        sock.setblocking(False)
        return sock

    @property
    def listen_address(self) -> Address:
        """Where the vehicle side sends to."""
        return self._vehicle_sock.getsockname()

    @property
    def service_side_address(self) -> Address:
        """The relay's source address as the service sees it (its replies go there)."""
        return self._service_sock.getsockname()

    def counters(self) -> dict[str, dict[str, int]]:
        return {"up": asdict(self.up.counters), "down": asdict(self.down.counters)}

    def start(self) -> LossyRelay:
        if self._thread is not None:
            raise RuntimeError("relay already started")
        self._thread = threading.Thread(target=self._run, name="lossy-relay", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """End the thread (within POLL_S plus one burst) and close the sockets; idempotent.
        Re-raises an error the thread died of."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(1.0)
            if self._thread.is_alive():
                raise RuntimeError("relay thread did not stop within 1 s")
        self._vehicle_sock.close()
        self._service_sock.close()
        if self._error is not None:
            err, self._error = self._error, None
            raise err

    def __enter__(self) -> LossyRelay:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _send(self, lane: _Lane, sock: socket.socket, datagrams: list[bytes], to: Address | None) -> None:
        for d in datagrams:
            if to is None:  # no vehicle-side peer yet: nowhere to send a reply
                lane.counters.errors += 1
                continue
            try:
                sock.sendto(d, to)
                lane.counters.forwarded += 1
            except OSError:
                lane.counters.errors += 1

    def _drain(self, sock: socket.socket, upstream: bool) -> None:
        lane = self.up if upstream else self.down
        out = self._service_sock if upstream else self._vehicle_sock
        for _ in range(READ_BURST):
            try:
                data, sender = sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. an ICMP port-unreachable reported on the socket
                lane.counters.errors += 1
                continue
            if upstream:
                self.vehicle_peer = sender
            now = time.monotonic()
            if self._blacked_out(data, upstream, now):
                lane.counters.blacked_out += 1
                continue
            to = self.forward if upstream else self.vehicle_peer
            self._send(lane, out, lane.admit(data, now), to)

    def _blacked_out(self, data: bytes, upstream: bool, now_s: float) -> bool:
        b = self.blackout
        if b is None:
            return False
        if self.blackout_until_s is None:
            if upstream or not b.trigger(data):
                return False
            self.blackout_until_s = now_s + b.duration_s
        return now_s < self.blackout_until_s

    def _run(self) -> None:
        try:
            with selectors.DefaultSelector() as sel:
                sel.register(self._vehicle_sock, selectors.EVENT_READ, True)
                sel.register(self._service_sock, selectors.EVENT_READ, False)
                while not self._stop.is_set():
                    for key, _ in sel.select(POLL_S):
                        self._drain(key.fileobj, key.data)  # type: ignore[arg-type]
                    now = time.monotonic()
                    self._send(
                        self.up, self._service_sock, self.up.overdue(now, self.hold_max_s), self.forward
                    )
                    self._send(
                        self.down,
                        self._vehicle_sock,
                        self.down.overdue(now, self.hold_max_s),
                        self.vehicle_peer,
                    )
        except BaseException as exc:  # handed to stop()
            self._error = exc
