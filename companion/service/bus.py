"""Zenoh publishing: {key_prefix}/fix (Fix JSON), {key_prefix}/status, and a queryable that answers
the last fix; the session opens in the background, so an absent router never blocks the service.
A liveliness token {key_prefix}/service/{zid} says the prefix is in use: a second service that
finds one when its session opens refuses to start (two services on one prefix would alternate
their statuses and answer one query twice); one that appears later is logged as an error.

listen() is `companion listen`: it prints what arrives on both keys as JSON lines.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import json
import logging
import math
import queue
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TextIO

import zenoh

from companion.fix import Fix
from companion.locators import key_prefix_error, locator_error

log = logging.getLogger(__name__)

ZENOH_MODES = ("peer", "client", "router")
_RETRY_MAX_S = 30.0
PREFIX_QUERY_S = 1.0  # liveliness query for another service on the prefix (answers come in ms)


class BusError(ValueError):
    """Bad Zenoh settings, in one line that names the key."""


def _check_prefix(prefix: str) -> None:
    why = key_prefix_error(prefix)
    if why is not None:
        raise BusError(f"zenoh.key_prefix: {prefix!r} {why}")


@dataclass(frozen=True)
class BusSettings:
    """[zenoh]. Endpoints are Zenoh locators such as 'tcp/127.0.0.1:7447'."""

    key_prefix: str = "companion/vehicle1"
    mode: str = "peer"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    multicast_scouting: bool = False
    retry_s: float = 1.0  # first wait before reopening a session that failed to open (doubles)

    def __post_init__(self) -> None:
        _check_prefix(self.key_prefix)
        if self.mode not in ZENOH_MODES:
            raise BusError(f"zenoh.mode: {self.mode!r} is not one of {', '.join(ZENOH_MODES)}")
        for label, eps in (("connect", self.connect), ("listen", self.listen)):
            for ep in eps:
                why = locator_error(ep)
                if why is not None:
                    raise BusError(f"zenoh.{label}: {ep!r} {why}")
        if self.mode == "client" and not self.connect and not self.multicast_scouting:
            raise BusError("zenoh.connect: client mode needs a router endpoint (or multicast_scouting)")
        if not self.retry_s > 0:
            raise BusError("zenoh retry_s must be > 0")

    @property
    def fix_key(self) -> str:
        return f"{self.key_prefix}/fix"

    @property
    def status_key(self) -> str:
        return f"{self.key_prefix}/status"

    @property
    def sighting_key(self) -> str:
        return f"{self.key_prefix}/sighting"

    @property
    def service_tokens(self) -> str:
        """Liveliness key expression of the services on this prefix (one token per session)."""
        return f"{self.key_prefix}/service/*"

    @classmethod
    def from_config(cls, zenoh_cfg: Any, **overrides: Any) -> BusSettings:
        """From companion.config's ZenohConfig."""
        return cls(
            key_prefix=zenoh_cfg.key_prefix,
            mode=zenoh_cfg.mode,
            connect=tuple(zenoh_cfg.connect),
            listen=tuple(zenoh_cfg.listen),
            multicast_scouting=getattr(zenoh_cfg, "multicast_scouting", False),
            **overrides,
        )

    def zenoh_config(self) -> zenoh.Config:
        """The session configuration (keys of zenoh's DEFAULT_CONFIG.json5)."""
        cfg = zenoh.Config()
        cfg.insert_json5("mode", json.dumps(self.mode))
        cfg.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        cfg.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        cfg.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        return cfg


def _clean(v: Any) -> Any:
    """JSON without NaN/inf (null, as in Fix JSON); tuples as lists."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {str(k): _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    return v


def status_json(status: dict[str, Any]) -> str:
    """The status payload: {"type": "status", ...} with non-finite numbers as null."""
    return json.dumps({"type": "status", **_clean(status)}, allow_nan=False, separators=(",", ":"))


class FixBus:
    """Publisher of fixes and status on one Zenoh session, opened by a background thread.

    publish_*() never block: before the session is up (or with nobody listening) they only
    remember the latest payload; it goes out once the session opens, and again whenever a
    subscriber appears (matching listener), so a late peer still gets the latest fix. The
    queryable on {prefix}/fix answers with the last fix at any time.
    """

    def __init__(self, settings: BusSettings, *, on_sighting: Callable[[bytes], None] | None = None) -> None:
        """on_sighting, if given, subscribes {prefix}/sighting: it gets each payload's bytes, on
        Zenoh's thread (hand them over; never block or raise there)."""
        self.settings = settings
        self._on_sighting = on_sighting
        self._lock = threading.Lock()
        self._closing = threading.Event()
        self._opened = threading.Event()
        self._thread: threading.Thread | None = None
        self._session: Any = None
        self._pub_fix: Any = None
        self._pub_status: Any = None
        self._entities: list[Any] = []
        self._last_fix: str | None = None
        self._last_status: str | None = None
        self.counters = {"fix_put": 0, "status_put": 0, "dropped": 0, "queries": 0, "open_failures": 0,
                         "prefix_conflicts": 0}
        self.last_error: str | None = None
        self.conflict: str | None = None  # another service held the prefix when the session opened
        self._settled = threading.Event()  # opened, or refused because of a conflict
        self._threads_before: set[int | None] = set()  # threads alive before start(): not ours to join
        self._start_checked = threading.Event()  # prefix_conflict() returned: the service runs

    # --- lifecycle -------------------------------------------------------------------------------

    def start(self) -> FixBus:
        """Open the session in the background (retrying with back-off until close())."""
        if self._thread is None:
            self._threads_before = {t.ident for t in threading.enumerate()}
            # A daemon thread only because zenoh.open may sit in a TCP connect to an absent
            # router: close() must never wait on it, and the process must still be able to exit.
            self._thread = threading.Thread(target=self._open_loop, name="zenoh-open", daemon=True)
            self._thread.start()
        return self

    def prefix_conflict(self, timeout_s: float, stop: threading.Event | None = None) -> str | None:
        """Wait up to timeout_s for the session (less once ``stop`` is set); why the prefix cannot
        be used, or None (also when the session is not open yet: it keeps trying, and checks when
        it opens)."""
        end = time.monotonic() + timeout_s
        while not self._settled.wait(min(0.05, max(0.0, end - time.monotonic()))):
            if time.monotonic() >= end or (stop is not None and stop.is_set()):
                break
        if self.conflict is None:
            self._start_checked.set()
        return self.conflict

    def wait_open(self, timeout_s: float) -> bool:
        """True once the session is open (for tests and for `companion listen`)."""
        return self._opened.wait(timeout_s)

    @property
    def is_open(self) -> bool:
        return self._opened.is_set()

    def has_subscribers(self, which: str = "fix") -> bool:
        """Whether Zenoh knows of a subscriber matching {prefix}/fix (or /status) right now."""
        with self._lock:
            pub = self._pub_fix if which == "fix" else self._pub_status
        try:
            return bool(pub is not None and pub.matching_status.matching)
        except zenoh.ZError:
            return False

    def peers(self) -> int:
        """Zenoh peers and routers this session is connected to right now."""
        with self._lock:
            s = self._session
        if s is None:
            return 0
        try:
            info = s.info
            return len(info.peers_zid()) + len(info.routers_zid())
        except zenoh.ZError:
            return 0

    def _open_loop(self) -> None:
        delay = self.settings.retry_s
        while not self._closing.is_set():
            try:
                session = zenoh.open(self.settings.zenoh_config())
            except zenoh.ZError as exc:
                self.counters["open_failures"] += 1
                self.last_error = str(exc).splitlines()[0]
                log.warning(
                    "zenoh: cannot open a %s session (%s); retrying in %.0f s",
                    self.settings.mode,
                    self.last_error,
                    delay,
                )
                if self._closing.wait(delay):
                    return
                delay = min(2 * delay, _RETRY_MAX_S)
                continue
            try:
                if self._prefix_taken(session):
                    session.close()
                    return
                self._declare(session)
            except zenoh.ZError as exc:
                self.last_error = str(exc).splitlines()[0]
                log.warning("zenoh: declaring on the session failed: %s", self.last_error)
                session.close()
                if self._closing.wait(delay):
                    return
                continue
            if self._closing.is_set():  # close() came while we were opening
                self._close_session()
            return

    def _prefix_taken(self, session: Any) -> bool:
        """Another session's liveliness token on {prefix}/service/*: note the conflict."""
        s = self.settings
        replies = session.liveliness().get(s.service_tokens, timeout=PREFIX_QUERY_S)
        others = [str(r.ok.key_expr) for r in replies if r.ok is not None]
        if not others:
            return False
        self.counters["prefix_conflicts"] += 1
        self.conflict = (f"zenoh.key_prefix {s.key_prefix!r} is taken by another running service "
                         f"(liveliness token {others[0]}): give each vehicle its own key_prefix")
        self._settled.set()
        if self._start_checked.is_set():  # the service started meanwhile: say it here
            log.error("zenoh: %s; not publishing", self.conflict)
        return True

    def _on_token(self, sample: Any, own: str) -> None:
        """Zenoh's thread: a service appeared on (or left) our prefix after we started."""
        key = str(sample.key_expr)
        if key != own and sample.kind == zenoh.SampleKind.PUT:
            self.counters["prefix_conflicts"] += 1
            log.error("zenoh: another service now publishes on %s (liveliness token %s): "
                      "statuses and fixes from two vehicles are mixed", self.settings.key_prefix, key)

    def _declare(self, session: Any) -> None:
        s = self.settings
        own = s.service_tokens.removesuffix("*") + str(session.info.zid())
        enc = zenoh.Encoding.APPLICATION_JSON
        pub_fix = session.declare_publisher(s.fix_key, encoding=enc)
        pub_status = session.declare_publisher(s.status_key, encoding=enc)
        entities = [
            session.liveliness().declare_token(own),
            session.liveliness().declare_subscriber(s.service_tokens, lambda smp: self._on_token(smp, own)),
            session.declare_queryable(s.fix_key, self._on_query),
            *([session.declare_subscriber(s.sighting_key, self._sighting)] if self._on_sighting else []),
            pub_fix.declare_matching_listener(lambda st: self._on_matching(st, "fix")),
            pub_status.declare_matching_listener(lambda st: self._on_matching(st, "status")),
        ]
        with self._lock:
            self._session, self._pub_fix, self._pub_status = session, pub_fix, pub_status
            self._entities = entities
            fix, status = self._last_fix, self._last_status
        self._opened.set()
        self._settled.set()
        log.info("zenoh: %s session open, publishing on %s/{fix,status}", s.mode, s.key_prefix)
        # Whatever was published before the session existed goes out now.
        if fix is not None:
            self._put("fix", fix)
        if status is not None:
            self._put("status", status)

    def _close_session(self) -> None:
        with self._lock:
            session, entities = self._session, self._entities
            self._session = self._pub_fix = self._pub_status = None
            self._entities = []
        for e in entities:
            with contextlib.suppress(zenoh.ZError):
                e.undeclare()
        if session is not None:
            try:
                session.close()
            except zenoh.ZError as exc:
                log.warning("zenoh: closing the session: %s", exc)

    def close(self, timeout_s: float = 2.0) -> None:
        """Undeclare and close, then wait (within timeout_s in all) for Zenoh's callback threads
        to end: they are Python threads its Rust side started, daemon ones when declared from
        the zenoh-open thread, and one still alive when the interpreter finalizes is killed by it
        (CPython <= 3.13), an abort through PyO3's panic guard."""
        end = time.monotonic() + timeout_s
        self._closing.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
        self._close_session()
        self._opened.clear()
        gc.collect()  # the undeclared entities' Python closures: their threads end with them
        me = threading.current_thread()
        for t in threading.enumerate():
            if t.ident not in self._threads_before and "pyo3" in t.name and t is not me:
                t.join(max(0.0, end - time.monotonic()))

    def __enter__(self) -> FixBus:
        return self.start()

    def __exit__(self, *_exc: Any) -> None:
        self.close()

    # --- publishing ------------------------------------------------------------------------------

    def _put(self, which: str, payload: str) -> bool:
        with self._lock:
            pub = self._pub_fix if which == "fix" else self._pub_status
        # Not under the lock: zenoh's threads call back into us (queryable, matching listener).
        if pub is None:
            self.counters["dropped"] += 1
            return False
        try:
            pub.put(payload, encoding=zenoh.Encoding.APPLICATION_JSON)
        except zenoh.ZError as exc:  # undeclared by close() meanwhile
            self.counters["dropped"] += 1
            self.last_error = str(exc)
            return False
        self.counters[f"{which}_put"] += 1
        return True

    def publish_fix(self, fix: Fix) -> bool:
        """Publish on {prefix}/fix (and keep it for the queryable). False if not sent yet."""
        payload = fix.to_json()
        with self._lock:
            self._last_fix = payload
        return self._put("fix", payload)

    def publish_status(self, status: dict[str, Any]) -> bool:
        """Publish {"type": "status", ...status} on {prefix}/status. False if not sent yet."""
        payload = status_json(status)
        with self._lock:
            self._last_status = payload
        return self._put("status", payload)

    @property
    def last_fix_json(self) -> str | None:
        with self._lock:
            return self._last_fix

    # --- zenoh callbacks (zenoh's own threads) ---------------------------------------------------

    def _sighting(self, sample: Any) -> None:
        try:
            self._on_sighting(sample.payload.to_bytes(), sender_of(sample))
        except Exception as exc:  # Zenoh's thread: say it, never raise into it
            log.warning("zenoh: a sighting could not be taken: %s", exc)

    def _on_query(self, query: Any) -> None:
        self.counters["queries"] += 1
        with self._lock:
            fix = self._last_fix
        try:
            if fix is None:
                query.reply_err(json.dumps({"error": "no fix yet"}), encoding=zenoh.Encoding.APPLICATION_JSON)
            else:
                query.reply(self.settings.fix_key, fix, encoding=zenoh.Encoding.APPLICATION_JSON)
        except zenoh.ZError as exc:
            log.warning("zenoh: answering a query failed: %s", exc)

    def _on_matching(self, status: Any, which: str) -> None:
        if not status.matching:
            return
        with self._lock:
            payload = self._last_fix if which == "fix" else self._last_status
        if payload is not None:
            self._put(which, payload)


def sender_of(sample: Any) -> str:
    """The Zenoh id of a sample's publisher, as it says (source info, which `companion sight` sets;
    without access control it is what the sender claims), or "unknown"."""
    with contextlib.suppress(AttributeError, TypeError):
        info = sample.source_info
        if info is not None:
            return str(info.source_id.zid)
    return "unknown"


# --- companion sight --------------------------------------------------------------------------


def sight(settings: BusSettings, sighting: dict[str, Any], *, timeout_s: float = 5.0,
          out: TextIO | None = None) -> int:
    """Publish one sighting on {prefix}/sighting and print the service's answer (the entry of
    its {prefix}/status "sightings" with our id) as one JSON line. 0 applied, 1 refused or no
    answer within timeout_s (then one line on stderr says what to check)."""
    import uuid

    out = out if out is not None else sys.stdout
    doc = {**sighting, "id": uuid.uuid4().hex[:16]}
    answers: queue.Queue[dict[str, Any]] = queue.Queue()

    def on_status(sample: Any) -> None:  # Zenoh's thread: decode, keep ours, never raise
        with contextlib.suppress(ValueError, TypeError, AttributeError):
            for a in json.loads(sample.payload.to_bytes()).get("sightings", []):
                if isinstance(a, dict) and a.get("id") == doc["id"]:
                    answers.put(a)

    try:
        session = zenoh.open(settings.zenoh_config())
    except zenoh.ZError as exc:
        print(f"companion sight: cannot open zenoh session: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 1
    sub = None
    try:
        sub = session.declare_subscriber(settings.status_key, on_status)
        # a publisher of our own, whose id goes with each put: the service names it in its answer
        pub = session.declare_publisher(settings.sighting_key, encoding=zenoh.Encoding.APPLICATION_JSON)
        deadline = time.monotonic() + timeout_s
        payload = json.dumps(doc)
        next_put = 0.0
        sn = 0
        while time.monotonic() < deadline:
            if time.monotonic() >= next_put:  # again until heard: a peer may join late
                sn += 1
                pub.put(payload, source_info=zenoh.SourceInfo(pub.id, sn))
                next_put = time.monotonic() + 1.0
            try:
                answer = answers.get(timeout=0.05)
            except queue.Empty:
                continue
            print(json.dumps(answer), file=out)
            return 0 if answer.get("outcome") == "applied" else 1
        print(f"companion sight: no answer on {settings.status_key} within {timeout_s:g} s (is a service "
              "running there with [zenoh] accept_sightings = true?)", file=sys.stderr)
        return 1
    finally:
        if sub is not None:
            with contextlib.suppress(zenoh.ZError):
                sub.undeclare()
        session.close()


# --- companion listen --------------------------------------------------------------------------


MAX_PAYLOAD_BYTES = 65536  # a fix or a status is a few kB


def payload_text(raw: bytes) -> tuple[str | None, str]:
    """A payload as the JSON text to print, or (None, why not in a few words)."""
    if len(raw) > MAX_PAYLOAD_BYTES:
        return None, f"{len(raw)} bytes, more than {MAX_PAYLOAD_BYTES}"
    try:
        text = raw.decode("utf-8")
        doc = json.loads(text)
    except UnicodeDecodeError:
        return None, f"{len(raw)} bytes, not UTF-8"
    except (ValueError, RecursionError):
        return None, f"{len(raw)} bytes, not JSON"
    if not isinstance(doc, dict):
        return None, "not a JSON object"
    return text, ""


def listen(
    settings: BusSettings,
    *,
    count: int | None = None,
    timeout_s: float | None = None,
    out: TextIO | None = None,
    stop: threading.Event | None = None,
    query_first: bool = True,
) -> int:
    """Print every fix/status payload under settings.key_prefix as one JSON line on `out`.

    First asks the queryable for the last fix (query_first), then subscribes. Stops after
    `count` lines, after timeout_s (monotonic), or when `stop` is set. A payload identical to
    the previous one on the same key (a republished fix) is printed once. Returns 0, or 1 if
    count lines did not arrive before the timeout.
    """
    out = out if out is not None else sys.stdout
    stop = stop or threading.Event()
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    inbox: queue.Queue[tuple[str, bytes]] = queue.Queue()

    def left() -> float | None:
        return None if deadline is None else max(0.0, deadline - time.monotonic())

    session = None
    delay = settings.retry_s
    while session is None:
        try:
            session = zenoh.open(settings.zenoh_config())
        except zenoh.ZError as exc:
            remaining = left()
            print(f"companion listen: cannot open zenoh session: {str(exc).splitlines()[0]}", file=sys.stderr)
            if remaining is not None and remaining <= 0:
                return 1
            if stop.wait(delay if remaining is None else min(delay, remaining)):
                return 0
            delay = min(2 * delay, _RETRY_MAX_S)

    def on_sample(sample: Any) -> None:  # Zenoh's thread: no decoding here, nothing to raise
        inbox.put((str(sample.key_expr), sample.payload.to_bytes()))

    def on_reply(reply: Any) -> None:
        ok = reply.ok
        if ok is not None:
            inbox.put((str(ok.key_expr), ok.payload.to_bytes()))

    warned_s, suppressed = -math.inf, 0

    printed = 0
    last: dict[str, str] = {}
    try:
        subs = [
            session.declare_subscriber(settings.fix_key, on_sample),
            session.declare_subscriber(settings.status_key, on_sample),
        ]
        if query_first:
            session.get(settings.fix_key, on_reply, timeout=2.0)
        try:
            while not stop.is_set() and (count is None or printed < count):
                remaining = left()
                if remaining is not None and remaining <= 0:
                    break
                try:
                    key, raw = inbox.get(timeout=0.1 if remaining is None else min(0.1, remaining))
                except queue.Empty:
                    continue
                payload, why = payload_text(raw)
                if payload is None:  # a warning a second at most, never the bytes themselves
                    now = time.monotonic()
                    if now - warned_s >= 1.0:
                        more = f" ({suppressed} more since the last warning)" if suppressed else ""
                        print(f"companion listen: ignored a payload on {key[:200]}: {why}{more}",
                              file=sys.stderr)
                        warned_s, suppressed = now, 0
                    else:
                        suppressed += 1
                    continue
                if last.get(key) == payload:
                    continue
                last[key] = payload
                out.write(payload + "\n")
                out.flush()
                printed += 1
        except KeyboardInterrupt:  # Ctrl-C ends an unbounded `companion listen` normally
            return 0
        for s in subs:
            s.undeclare()
    finally:
        session.close()
    return 1 if count is not None and printed < count else 0


def main(argv: list[str]) -> int:
    """`python -m companion.service.bus --prefix P --connect tcp/127.0.0.1:7447 --count 1 --timeout 5`."""
    p = argparse.ArgumentParser(prog="companion listen", description="Print fixes and status from Zenoh.")
    p.add_argument("--prefix", default="companion/vehicle1")
    p.add_argument("--mode", default="peer", choices=ZENOH_MODES)
    p.add_argument("--connect", action="append", default=[], metavar="LOCATOR")
    p.add_argument("--listen", action="append", default=[], metavar="LOCATOR")
    p.add_argument("--multicast-scouting", action="store_true")
    p.add_argument("--count", type=int)
    p.add_argument("--timeout", type=float, metavar="S")
    p.add_argument("--no-query", action="store_true", help="do not ask for the last fix first")
    a = p.parse_args(argv)
    try:
        settings = BusSettings(
            key_prefix=a.prefix,
            mode=a.mode,
            connect=tuple(a.connect),
            listen=tuple(a.listen),
            multicast_scouting=a.multicast_scouting,
        )
    except BusError as exc:
        print(f"companion listen: error: {exc}", file=sys.stderr)
        return 2
    return listen(settings, count=a.count, timeout_s=a.timeout, query_first=not a.no_query)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
