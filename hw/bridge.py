r"""The phone-host bridge: authenticated bundle pushes and a telemetry stream.

The phone runs a :class:`BundleReceiver` (pure Python: ``socket``, ``hmac``,
``threading``); the host runs ``phonebots deploy BUNDLE --to HOST`` (:func:`push_bundle`,
:func:`stream_telemetry`). One request per TCP connection, in UTF-8 JSON lines:

1. phone → host: ``{"bridge": "phonebots", "version": 1, "nonce": "<32 hex digits>"}``
   (or, when the phone is busy, a refusal line instead, see 3.)
2. host → phone, either a push, followed by exactly ``size`` bytes of bundle JSON::

       {"op": "push", "size": N, "sha256": "<sha256 of the bytes>",
        "mac": HMAC-SHA256(token, "push|<nonce>|<N>|<sha256 of the bytes>")}

   or a telemetry subscription::

       {"op": "telemetry", "mac": HMAC-SHA256(token, "telemetry|<nonce>")}

3. phone → host: ``{"ok": true, "hash": "<bundle content hash>"}`` (``{"ok": true}``
   for a subscription) or ``{"ok": false, "error": "<reason>"}``; after an accepted
   subscription, telemetry records as NDJSON lines (:mod:`hw.telemetry`) until either
   side closes.

The token never crosses the network: the MAC proves it, bound to this connection's
nonce (a recorded request cannot be replayed) and to the bundle's bytes (the header
carries their SHA-256, which the MAC covers, and the phone checks the bytes against it:
a changed bundle fails). Because the header alone authenticates, the phone verifies the
MAC *before* it reads any byte of the body: a client without the token can hold a
connection only until its header is due. (Hosts older than the ``sha256`` field are
refused with a reason that names it.)

Every JSON line either side parses (header, hello, reply, the bundle) goes through
:func:`untrusted.loads` (size, depth, integer range, finite numbers, no repeated keys),
then each field's type is checked before use. The phone refuses — and keeps its current
bundle — with a reason naming the field: a header over 4 KB (``MAX_HEADER``), not JSON,
not an object, an op other than ``push``/``telemetry``, an unknown field, a ``size``
that is not an integer (bools are not integers) or is negative or over the bundle limit
(1 MB), a ``sha256`` or ``mac`` that is not a string of 64 lowercase hex digits, a
missing or wrong MAC, a body shorter than announced or not matching ``sha256``, and a
body that is not a valid bundle (:func:`behaviours.bundle_format.parse_bundle`: schema,
finite numbers, known layers, content hash). An accepted bundle replaces the old one
atomically (a temporary file, then ``os.replace``), so a crash mid-write never leaves
half a bundle; concurrent pushes are stored one at a time, the last one wins.

Limits and deadlines (constructor arguments; the defaults in brackets):

* **Deadlines, not idle timeouts.** A request's header must be complete within
  ``timeout_s`` [5 s] of the accept, however the bytes trickle in. The body must be
  complete within ``timeout_s + size / min_rate_bps`` of the header [64 KiB/s: 5.2 s
  for a 10 KB bundle, 20.3 s for 1 MB]; the rate is far below Wi-Fi or ``adb forward``
  and far above a client that drips bytes. A refused request is drained (so that the
  reason reaches the client rather than being lost to a TCP reset) for at most
  ``DRAIN_S`` [0.5 s] plus its announced body at ``min_rate_bps``.
* **Concurrency.** Each connection is served by its own thread, at most
  ``max_connections`` [8] at a time. When all are taken, a new connection evicts the
  oldest one that is still waiting for its header or being drained after a refusal
  (neither has proven the token: a legitimate host sends its header within one round
  trip of the hello); that one gets ``{"ok": false, "error": "busy: dropped ..."}``.
  When none can be evicted (every slot holds an authenticated push), the new connection
  gets the one line ``{"ok": false, "error": "busy: ..."}`` instead of the hello and is
  closed. (An evicted connection's thread ends within 0.2 s; counting them, at most
  twice the bound of threads exist at once.) The kernel queues up to ``LISTEN_BACKLOG``
  [1024] connections not yet accepted, so a burst does not drop a host's SYN.
* **Robustness.** No exception in a handler ends the server: it is logged
  (:mod:`logging`, logger ``hw.bridge``; unexpected ones at ERROR and counted in
  ``errors``), that connection is refused and closed, and serving goes on; a failing
  ``accept`` (e.g. out of file descriptors) is logged and retried.
* **Telemetry.** At most ``max_subscribers`` [4] subscribers, each with its own sender
  thread and a queue of at most ``telemetry_queue`` [1000] lines (5 s at 200 Hz).
  :meth:`BundleReceiver.write` only appends to these queues and releases each thread's
  wake-up lock (a release never waits); it takes no lock shared with the network, so the
  control loop's call returns in microseconds whatever the subscribers do. Queue
  policy: when a subscriber's queue is full, its **oldest line is dropped** (counted in
  ``dropped_lines``; the records' ``t`` shows the gap); a subscriber whose send of one
  batch (at most 64 KB) does not complete within ``send_timeout_s`` [2 s] — one that
  stopped reading — is **dropped** (disconnected). A reader slower than the stream thus
  loses its oldest lines; a reader that stalls is cut off.

Use it on a network you trust or through ``adb forward``: the MAC authenticates, it
does not encrypt (a bundle holds no secrets).
"""

from __future__ import annotations

import collections
import hashlib
import hmac
import json
import logging
import os
import re
import secrets
import socket
import threading
import time
from pathlib import Path

from behaviours.bundle_format import MAX_BYTES, BundleError, parse_bundle
from untrusted import UntrustedError, loads, short

__all__ = ["BridgeError", "BundleReceiver", "push_bundle", "stream_telemetry", "mac_for", "MIN_TOKEN_CHARS"]

log = logging.getLogger(__name__)

MIN_TOKEN_CHARS = 16
MAX_HEADER = 4096
DEFAULT_PORT = 8765
#: defaults of the receiver's limits (module docstring)
TIMEOUT_S = 5.0
MIN_RATE_BPS = 64 * 1024
MAX_CONNECTIONS = 8
MAX_SUBSCRIBERS = 4
TELEMETRY_QUEUE = 1000
SEND_TIMEOUT_S = 2.0
DRAIN_S = 0.5
#: connections the kernel queues for accept (capped by net.core.somaxconn): a burst
#: beyond it has its SYNs dropped, and a client retries only after a second
LISTEN_BACKLOG = 1024
#: the most bytes a subscriber's thread sends in one call
BATCH_BYTES = 65536
#: the longest telemetry line stream_telemetry accepts
MAX_TELEMETRY_LINE = 65536

_HEX64 = re.compile(r"[0-9a-f]{64}")
_HEX32 = re.compile(r"[0-9a-f]{32}")
_FIELDS = {"push": ("op", "size", "sha256", "mac"), "telemetry": ("op", "mac")}
_EVICTABLE = ("hello", "header", "closing")


class BridgeError(RuntimeError):
    """A bridge request that failed or was refused."""


class _Refuse(Exception):
    """Refuse this request with the reason given (internal)."""


class _Evicted(Exception):
    """This connection was dropped to make room (internal)."""


def _check_token(token) -> bytes:
    if not isinstance(token, str) or len(token) < MIN_TOKEN_CHARS:
        raise BridgeError(f"the token must be a string of at least {MIN_TOKEN_CHARS} characters")
    return token.encode("utf-8")


def _push_message(nonce: str, size: int, digest: str) -> bytes:
    return f"push|{nonce}|{size}|{digest}".encode()


def mac_for(token: str, op: str, nonce: str, body: bytes | None = None) -> str:
    """The request's MAC (module docstring)."""
    if op == "push":
        msg = _push_message(nonce, len(body), hashlib.sha256(body).hexdigest())
    else:
        msg = f"{op}|{nonce}".encode()
    return hmac.new(_check_token(token), msg, hashlib.sha256).hexdigest()




def _path(key) -> str:
    return f"$.{key}" if isinstance(key, str) and key.isidentifier() and len(key) <= 40 else f"$[{short(key)}]"


def _kind(v) -> str:
    return {dict: "an object", list: "an array", str: "a string", bool: "a bool"}.get(type(v), type(v).__name__)


def _send_line(sock: socket.socket, obj: dict, timeout_s: float) -> None:
    sock.settimeout(max(timeout_s, 0.001))
    sock.sendall((json.dumps(obj, separators=(",", ":")) + "\n").encode())


# -- the phone's side -----------------------------------------------------------------
class _Conn:
    """One connection being served: its socket, what it is doing, since when."""

    __slots__ = ("sock", "phase", "since", "evicted")

    def __init__(self, sock: socket.socket) -> None:
        self.sock, self.phase, self.since, self.evicted = sock, "hello", time.monotonic(), False


class _Subscriber:
    """A telemetry subscriber: its socket, its bounded queue of lines, its thread."""

    def __init__(self, sock: socket.socket, queue_lines: int) -> None:
        self.sock = sock
        self.queue: collections.deque[bytes] = collections.deque(maxlen=queue_lines)
        self.wake = threading.Lock()  # released by put() to wake the thread: never blocks the caller
        self.wake.acquire()
        self.dropped_lines = 0
        self.closed = False
        self.thread: threading.Thread | None = None

    def put(self, data: bytes) -> None:
        """Called by the control loop: O(1), no lock shared with the network."""
        q = self.queue
        if len(q) == q.maxlen:
            self.dropped_lines += 1
        q.append(data)  # a full deque drops its oldest line
        self.signal()

    def signal(self) -> None:
        if self.wake.locked():
            try:
                self.wake.release()  # a raw lock's release never waits
            except RuntimeError:  # released by another writer meanwhile
                pass


class BundleReceiver:
    """The phone's side: accept authenticated pushes into ``bundle_path`` and serve the
    telemetry stream. ``write(line)`` publishes one telemetry line to every subscriber
    (so a :class:`hw.telemetry.Telemetry` can stream into it) and never blocks;
    ``on_bundle(data)``, if given, is called with each accepted bundle before the reply
    (the phone restarts its loop there). The limits and deadlines are the module
    docstring's; ``refused`` keeps the latest 256 refusal reasons, ``refusals`` counts
    them all, ``errors`` counts unexpected exceptions (each logged)."""

    def __init__(
        self,
        token: str,
        bundle_path,
        host: str = "127.0.0.1",
        port: int = DEFAULT_PORT,
        timeout_s: float = TIMEOUT_S,
        on_bundle=None,
        *,
        min_rate_bps: float = MIN_RATE_BPS,
        max_connections: int = MAX_CONNECTIONS,
        max_subscribers: int = MAX_SUBSCRIBERS,
        telemetry_queue: int = TELEMETRY_QUEUE,
        send_timeout_s: float = SEND_TIMEOUT_S,
        drain_s: float = DRAIN_S,
    ) -> None:
        self._key = _check_token(token)
        for name, v in (("timeout_s", timeout_s), ("min_rate_bps", min_rate_bps), ("send_timeout_s", send_timeout_s)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        for name, v in (("max_connections", max_connections), ("max_subscribers", max_subscribers),
                        ("telemetry_queue", telemetry_queue)):  # fmt: skip
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        if isinstance(drain_s, bool) or not isinstance(drain_s, (int, float)) or not drain_s >= 0:
            raise ValueError(f"drain_s must be a non-negative number, got {drain_s!r}")
        self.token = token
        self.bundle_path = Path(bundle_path)
        self.timeout_s = float(timeout_s)
        self.min_rate_bps = float(min_rate_bps)
        self.max_connections = max_connections
        self.max_subscribers = max_subscribers
        self.telemetry_queue = telemetry_queue
        self.send_timeout_s = float(send_timeout_s)
        self.drain_s = float(drain_s)
        self.on_bundle = on_bundle
        self.server = socket.create_server((host, port), backlog=LISTEN_BACKLOG)
        self.port = self.server.getsockname()[1]
        self.accepted = 0
        self.refusals = 0
        self.errors = 0
        self.dropped_subscribers = 0
        self.refused: collections.deque[str] = collections.deque(maxlen=256)
        self._conns: set[_Conn] = set()
        self._subs: tuple[_Subscriber, ...] = ()  # replaced, never mutated: write() reads it lock-free
        self._lock = threading.Lock()  # connections, subscribers and counters; never taken by write()
        self._bundle_lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop = False

    # -- serving -------------------------------------------------------------------
    def start(self) -> BundleReceiver:
        """Serve in a background thread."""
        self._thread = threading.Thread(target=self.serve_forever, name="phonebots-bridge", daemon=True)
        self._thread.start()
        return self

    @property
    def alive(self) -> bool:
        """Whether the serving thread runs."""
        return self._thread is not None and self._thread.is_alive()

    @property
    def active(self) -> int:
        """Connections being served now (telemetry subscribers not included)."""
        with self._lock:
            return sum(not c.evicted for c in self._conns)

    @property
    def phases(self) -> dict[str, int]:
        """How many connections are in each phase ('hello', 'header', 'body', 'closing')."""
        with self._lock:
            return dict(collections.Counter(c.phase for c in self._conns if not c.evicted))

    def serve_forever(self) -> None:
        self.server.settimeout(0.2)
        while not self._stop:
            try:
                conn, _ = self.server.accept()
            except TimeoutError:
                continue
            except OSError as exc:
                if self._stop:
                    break
                log.warning("bridge: accept failed (%s); retrying", exc)
                time.sleep(0.05)
                continue
            try:
                self._dispatch(conn)
            except Exception:
                self._count_error("dispatching a connection")
                conn.close()

    def _dispatch(self, conn: socket.socket) -> None:
        """Serve ``conn`` in a thread of its own, evict an idle connection to make room,
        or refuse it as busy (module docstring)."""
        c = None
        with self._lock:
            live = [x for x in self._conns if not x.evicted]
            room = len(live) < self.max_connections
            if not room:
                idle = [x for x in live if x.phase in _EVICTABLE]
                if idle:
                    self._evict(min(idle, key=lambda x: x.since))
                    room = True
            if room and len(self._conns) < 2 * self.max_connections:  # evicted ones finish within ms
                c = _Conn(conn)
                self._conns.add(c)
        if c is None:
            reason = f"busy: {self.max_connections} requests in progress (the limit); try again shortly"
            self._note_refusal(reason)
            try:
                conn.setblocking(False)  # a fresh connection's buffer takes one line at once
                conn.send((json.dumps({"ok": False, "error": reason}) + "\n").encode())
            except OSError:
                pass
            conn.close()
            return
        try:
            threading.Thread(target=self._serve_one, args=(c,), name="phonebots-bridge-conn", daemon=True).start()
        except RuntimeError:  # cannot start a thread
            self._count_error("starting a connection's thread")
            self._release(c)
            conn.close()

    def _evict(self, c: _Conn) -> None:
        """Make ``c``'s thread give up (called with the lock held)."""
        c.evicted = True
        try:
            c.sock.shutdown(socket.SHUT_RD)  # wakes its thread's recv
        except OSError:
            pass

    def _release(self, c: _Conn) -> None:
        with self._lock:
            self._conns.discard(c)

    def close(self) -> None:
        self._stop = True
        self.server.close()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        with self._lock:
            conns, subs, self._subs = list(self._conns), self._subs, ()
            for c in conns:
                self._evict(c)
        for s in subs:
            self._close_subscriber(s)
        for s in subs:
            if s.thread is not None and s.thread is not threading.current_thread():
                s.thread.join(timeout=1.0)

    def handle(self, conn: socket.socket) -> None:
        """Serve one connection in the calling thread (module docstring)."""
        c = _Conn(conn)
        with self._lock:
            self._conns.add(c)
        self._serve_one(c)

    def _serve_one(self, c: _Conn) -> None:
        try:
            try:
                self._serve(c)
            except _Evicted:
                reason = "the phone is closing" if self._stop else "busy: dropped to make room (no header yet)"
                self._note_refusal(reason)
                try:
                    _send_line(c.sock, {"ok": False, "error": reason}, 0.2)
                except OSError:
                    pass
            except _Refuse as exc:
                self._refuse(c, str(exc))
            except OSError as exc:  # the peer reset or went away
                log.info("bridge: a connection failed: %s", exc)
                self._refuse(c, f"connection error: {exc.__class__.__name__}")
            except Exception as exc:
                self._count_error("serving a request")
                self._refuse(c, f"internal error ({exc.__class__.__name__}); see the phone's log")
        except Exception:  # the refusal itself failed
            self._count_error("refusing a request")
        finally:
            if c.sock is not None:
                c.sock.close()
            self._release(c)

    def _count_error(self, doing: str) -> None:
        log.exception("bridge: unexpected error %s; serving goes on", doing)
        with self._lock:
            self.errors += 1

    def _note_refusal(self, reason: str) -> None:
        log.info("bridge: refused a request: %s", reason)
        with self._lock:
            self.refusals += 1
            self.refused.append(reason)

    def _refuse(self, c: _Conn, reason: str, expect_bytes: int = 0) -> None:
        self._note_refusal(reason)
        try:
            _send_line(c.sock, {"ok": False, "error": reason}, min(1.0, self.timeout_s))
        except OSError:
            pass
        self._close_gracefully(c, expect_bytes)

    def _close_gracefully(self, c: _Conn, expect_bytes: int = 0) -> None:
        """Close after the reply has left: stop sending, then read and discard what the
        client still sends, for at most ``drain_s`` plus ``expect_bytes`` at the minimum
        rate (closing with unread bytes would reset the connection and could destroy the
        reply before the client reads it). Evictable meanwhile."""
        with self._lock:
            if c.evicted:
                return
            c.phase = "closing"
        deadline = time.monotonic() + self.drain_s + expect_bytes / self.min_rate_bps
        limit = expect_bytes + MAX_BYTES + MAX_HEADER
        try:
            c.sock.shutdown(socket.SHUT_WR)
            seen = 0
            while seen < limit and not c.evicted:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                c.sock.settimeout(remaining)
                chunk = c.sock.recv(65536)
                if not chunk:
                    break
                seen += len(chunk)
        except OSError:
            pass

    def _phase(self, c: _Conn, phase: str) -> None:
        with self._lock:
            if c.evicted:
                raise _Evicted
            c.phase = phase

    def _recv(self, c: _Conn, n: int, deadline: float, late: str) -> bytes:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise _Refuse(late)
        c.sock.settimeout(remaining)
        try:
            chunk = c.sock.recv(n)
        except TimeoutError:
            raise _Refuse(late) from None
        if c.evicted:
            raise _Evicted
        return chunk

    def _serve(self, c: _Conn) -> None:
        """One request (module docstring); raises _Refuse or _Evicted to refuse it."""
        header_deadline = c.since + self.timeout_s
        nonce = secrets.token_hex(16)
        _send_line(c.sock, {"bridge": "phonebots", "version": 1, "nonce": nonce}, header_deadline - time.monotonic())
        self._phase(c, "header")
        late = f"the header did not arrive within {self.timeout_s:g} s"
        buf = bytearray()
        while (end := buf.find(b"\n")) < 0:
            if len(buf) > MAX_HEADER:
                raise _Refuse(f"a header line over {MAX_HEADER} bytes")
            chunk = self._recv(c, MAX_HEADER + 1, header_deadline, late)
            if not chunk:
                raise _Refuse("the connection closed mid-line")
            buf += chunk
        if end > MAX_HEADER:
            raise _Refuse(f"a header line over {MAX_HEADER} bytes")
        head = _parse_header(bytes(buf[:end]))
        rest = bytes(buf[end + 1 :])
        if head["op"] == "telemetry":
            want = hmac.new(self._key, f"telemetry|{nonce}".encode(), hashlib.sha256).hexdigest()
            if not hmac.compare_digest(head["mac"].encode(), want.encode()):
                raise _Refuse("unauthenticated: wrong mac")
            return self._subscribe(c)
        size, digest = head["size"], head["sha256"]
        want = hmac.new(self._key, _push_message(nonce, size, digest), hashlib.sha256).hexdigest()
        if not hmac.compare_digest(head["mac"].encode(), want.encode()):
            return self._refuse(c, "unauthenticated: wrong mac", expect_bytes=size)
        # authenticated: the body may take its time, within its deadline
        self._phase(c, "body")
        body_s = self.timeout_s + size / self.min_rate_bps
        deadline = time.monotonic() + body_s
        body = bytearray(rest[:size])
        while len(body) < size:
            chunk = self._recv(
                c, min(65536, size - len(body)), deadline, f"the body did not arrive within {body_s:.3g} s "
                f"({len(body)} of {size} bytes; the minimum rate is {self.min_rate_bps:g} B/s)"
            )  # fmt: skip
            if not chunk:
                raise _Refuse(f"the body ended after {len(body)} of {size} bytes")
            body += chunk
        body = bytes(body)
        if not hmac.compare_digest(hashlib.sha256(body).hexdigest().encode(), digest.encode()):
            raise _Refuse("the body does not match the header's sha256")
        try:
            data = parse_bundle(body)  # the one bundle reader: limits, schema, hash
        except BundleError as exc:
            raise _Refuse(f"invalid bundle: {exc}") from None
        with self._bundle_lock:
            self._replace(body)
            with self._lock:
                self.accepted += 1
            # hand the bundle over before answering: a pusher that reads "ok" knows the
            # receiver has it (the phone's callback only signals its loop to restart)
            if self.on_bundle is not None:
                self.on_bundle(data)
        h = data.get("hash", "")
        _send_line(c.sock, {"ok": True, "hash": h if isinstance(h, str) else ""}, self.timeout_s)
        self._close_gracefully(c)
        return None

    def _replace(self, body: bytes) -> None:
        tmp = self.bundle_path.with_name(f".{self.bundle_path.name}.{secrets.token_hex(4)}.tmp")
        try:
            with open(tmp, "wb") as fh:
                fh.write(body)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, self.bundle_path)
        finally:
            if tmp.exists():
                tmp.unlink()

    # -- telemetry -----------------------------------------------------------------
    def _subscribe(self, c: _Conn) -> None:
        with self._lock:
            if c.evicted:
                raise _Evicted
            if len(self._subs) >= self.max_subscribers:
                raise _Refuse(f"busy: {self.max_subscribers} telemetry subscribers already (the limit)")
            sub = _Subscriber(c.sock, self.telemetry_queue)
            self._subs = (*self._subs, sub)  # lines written from now on queue up behind the reply
            c.sock = None  # handed over: the subscriber's thread closes it
            self._conns.discard(c)
        try:
            _send_line(sub.sock, {"ok": True}, self.send_timeout_s)
            sub.thread = threading.Thread(target=self._pump, args=(sub,), name="phonebots-telemetry", daemon=True)
            sub.thread.start()
        except Exception as exc:
            log.info("bridge: a telemetry subscriber failed at once: %s", exc)
            self._drop(sub)

    def _pump(self, sub: _Subscriber) -> None:
        """A subscriber's thread: send its queue in batches, drop it when a send does not
        complete within send_timeout_s."""
        try:
            sub.sock.settimeout(self.send_timeout_s)
            while not sub.closed:
                sub.wake.acquire(timeout=1.0)
                while sub.queue and not sub.closed:
                    batch = bytearray()
                    while sub.queue and len(batch) < BATCH_BYTES:
                        batch += sub.queue.popleft()
                    sub.sock.sendall(batch)
        except TimeoutError:
            log.info("bridge: dropped a telemetry subscriber that stopped reading (%g s send)", self.send_timeout_s)
        except OSError as exc:
            if not sub.closed:
                log.info("bridge: a telemetry subscriber went away: %s", exc)
        except Exception:
            self._count_error("sending telemetry")
        finally:
            self._drop(sub)

    def _drop(self, sub: _Subscriber) -> None:
        with self._lock:
            if sub in self._subs:
                self._subs = tuple(s for s in self._subs if s is not sub)
                if not self._stop:
                    self.dropped_subscribers += 1
        self._close_subscriber(sub)

    @staticmethod
    def _close_subscriber(sub: _Subscriber) -> None:
        sub.closed = True
        sub.signal()
        try:
            sub.sock.shutdown(socket.SHUT_RDWR)  # wakes a blocked send
        except OSError:
            pass
        sub.sock.close()

    def write(self, line: str) -> None:
        """Queue one telemetry line for every subscriber; never blocks (module docstring)."""
        subs = self._subs
        if subs:
            data = line.encode()
            for s in subs:
                s.put(data)

    @property
    def subscribers(self) -> int:
        return len(self._subs)

    @property
    def subscriber_stats(self) -> list[dict]:
        """Each current subscriber's queued and dropped lines."""
        return [{"queued": len(s.queue), "dropped_lines": s.dropped_lines} for s in self._subs]

    @property
    def dropped_lines(self) -> int:
        """Lines dropped from the current subscribers' full queues."""
        return sum(s.dropped_lines for s in self._subs)


def _parse_header(line: bytes) -> dict:
    """The request header, every field checked; raises _Refuse naming the bad field."""
    try:
        head = loads(line, "the header", max_bytes=MAX_HEADER, max_depth=2)
    except UntrustedError as exc:
        raise _Refuse(str(exc)) from None
    if not isinstance(head, dict):
        raise _Refuse(f"the header: must be a JSON object with op 'push' or 'telemetry', got {_kind(head)}")
    op = head.get("op")
    if not isinstance(op, str) or op not in _FIELDS:
        raise _Refuse(f"the header: $.op: must be 'push' or 'telemetry', got {short(op)}")
    for key in head:
        if key not in _FIELDS[op]:
            raise _Refuse(f"the header: {_path(key)}: not a field of a {op} request (fields: {', '.join(_FIELDS[op])})")
    if op == "push":
        size = head.get("size")
        if "size" not in head:
            raise _Refuse("the header: $.size: missing")
        if isinstance(size, bool) or not isinstance(size, int):
            raise _Refuse(f"the header: $.size: must be a non-negative integer, got {_kind(size)} {short(size)}")
        if size < 0:
            raise _Refuse(f"the header: $.size: must be a non-negative integer, got {size}")
        if size > MAX_BYTES:
            raise _Refuse(f"the header: $.size: a bundle of {size} bytes is over the limit of {MAX_BYTES}")
    if "mac" not in head:
        raise _Refuse("unauthenticated: no mac (the header: $.mac: missing)")
    mac = head["mac"]
    if not isinstance(mac, str) or not _HEX64.fullmatch(mac):
        raise _Refuse(f"unauthenticated: the header: $.mac: must be 64 lowercase hex digits, got {short(mac)}")
    if op == "push":
        digest = head.get("sha256")
        if not isinstance(digest, str) or not _HEX64.fullmatch(digest):
            got = "nothing (update the host)" if "sha256" not in head else short(digest)
            raise _Refuse(f"the header: $.sha256: must be the body's SHA-256 in 64 lowercase hex digits, got {got}")
    return head


# -- the host's side ------------------------------------------------------------------
def _read_line(sock: socket.socket, limit: int, deadline: float, what: str) -> tuple[bytes, bytes]:
    """One line (without its newline) and what came after it, by ``deadline``."""
    buf = bytearray()
    while (end := buf.find(b"\n")) < 0:
        if len(buf) > limit:
            raise BridgeError(f"{what}: a line over {limit} bytes")
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise BridgeError(f"{what}: no complete line in time")
        sock.settimeout(remaining)
        try:
            chunk = sock.recv(limit + 1)
        except TimeoutError:
            raise BridgeError(f"{what}: no complete line in time") from None
        except OSError as exc:
            raise BridgeError(f"{what}: {exc}") from None
        if not chunk:
            raise BridgeError(f"{what}: the connection closed mid-line")
        buf += chunk
    if end > limit:
        raise BridgeError(f"{what}: a line over {limit} bytes")
    return bytes(buf[:end]), bytes(buf[end + 1 :])


def _json_line(line: bytes, what: str, fields: tuple[str, ...]) -> dict:
    try:
        obj = loads(line, what, max_bytes=MAX_HEADER, max_depth=2)
    except UntrustedError as exc:
        raise BridgeError(str(exc)) from None
    if not isinstance(obj, dict):
        raise BridgeError(f"{what}: must be a JSON object, got {_kind(obj)}")
    for key in obj:
        if key not in fields:
            raise BridgeError(f"{what}: {_path(key)}: not a field of it (fields: {', '.join(fields)})")
    return obj


def _check_refusal(obj: dict, what: str) -> None:
    """Raise the phone's refusal, if ``obj`` is one."""
    ok = obj.get("ok")
    if "ok" in obj and not isinstance(ok, bool):
        raise BridgeError(f"{what}: $.ok: must be a bool, got {_kind(ok)}")
    if ok is False:
        error = obj.get("error", "no reason given")
        if not isinstance(error, str):
            raise BridgeError(f"the phone refused (with {what}: $.error: {_kind(error)}, not a string)")
        raise BridgeError(f"the phone refused: {error}")


def _connect(host: str, port: int, timeout_s: float) -> tuple[socket.socket, str]:
    deadline = time.monotonic() + timeout_s
    try:
        sock = socket.create_connection((host, port), timeout=timeout_s)
    except OSError as exc:
        raise BridgeError(f"cannot connect to {host}:{port}: {exc}") from None
    try:
        line, _ = _read_line(sock, MAX_HEADER, deadline, f"the hello of {host}:{port}")
        hello = _json_line(line, f"the hello of {host}:{port}", ("bridge", "version", "nonce", "ok", "error"))
        _check_refusal(hello, "the hello")
        version, nonce = hello.get("version"), hello.get("nonce")
        if hello.get("bridge") != "phonebots":
            raise BridgeError(f"{host}:{port} is not a phonebots bridge")
        if isinstance(version, bool) or version != 1:
            raise BridgeError(f"{host}:{port} speaks bridge version {short(version)}, this host speaks 1")
        if not isinstance(nonce, str) or not _HEX32.fullmatch(nonce):
            raise BridgeError(f"the hello of {host}:{port}: $.nonce: must be 32 hex digits, got {short(nonce)}")
    except BaseException:
        sock.close()
        raise
    return sock, nonce


def _reply(sock: socket.socket, timeout_s: float, fields: tuple[str, ...]) -> tuple[dict, bytes]:
    """The phone's reply and the bytes after it; raises the refusal."""
    line, rest = _read_line(sock, MAX_HEADER, time.monotonic() + timeout_s, "the phone's reply")
    reply = _json_line(line, "the phone's reply", ("ok", "error", *fields))
    _check_refusal(reply, "the reply")
    if reply.get("ok") is not True:
        raise BridgeError("the phone's reply: $.ok: missing")
    return reply, rest


def push_bundle(host: str, port: int, token: str, body: bytes, timeout_s: float = TIMEOUT_S) -> dict:
    """Push a bundle's bytes; the phone's reply (raises :class:`BridgeError` if refused).
    Each step has a deadline: ``timeout_s`` for the hello and for the reply, ``timeout_s``
    plus the body at the minimum rate for sending."""
    _check_token(token)
    body = bytes(body)
    if len(body) > MAX_BYTES:
        raise BridgeError(f"a bundle of {len(body)} bytes is over the limit of {MAX_BYTES}")
    sock, nonce = _connect(host, port, timeout_s)
    with sock:
        head = {
            "op": "push",
            "size": len(body),
            "sha256": hashlib.sha256(body).hexdigest(),
            "mac": mac_for(token, "push", nonce, body),
        }
        try:
            sock.settimeout(timeout_s + len(body) / MIN_RATE_BPS)  # sendall's total, not per send
            sock.sendall((json.dumps(head) + "\n").encode() + body)
        except OSError:
            pass  # the phone stopped reading: its reply says why
        reply, _ = _reply(sock, timeout_s, ("hash",))
        if not isinstance(reply.get("hash", ""), str):
            raise BridgeError(f"the phone's reply: $.hash: must be a string, got {_kind(reply['hash'])}")
        return reply


def stream_telemetry(host: str, port: int, token: str, out, seconds: float, timeout_s: float = TIMEOUT_S) -> int:
    """Subscribe and copy telemetry lines to ``out`` (a text file) for ``seconds``;
    returns the number of lines."""
    _check_token(token)
    sock, nonce = _connect(host, port, timeout_s)
    n = 0
    with sock:
        try:
            _send_line(sock, {"op": "telemetry", "mac": mac_for(token, "telemetry", nonce)}, timeout_s)
        except OSError as exc:
            raise BridgeError(f"cannot subscribe at {host}:{port}: {exc}") from None
        _, buf = _reply(sock, timeout_s, ())
        end = time.monotonic() + seconds
        while True:
            *lines, buf = buf.split(b"\n")
            for line in lines:
                out.write(line.decode("utf-8", errors="replace") + "\n")
                n += 1
            if len(buf) > MAX_TELEMETRY_LINE:
                raise BridgeError(f"a telemetry line over {MAX_TELEMETRY_LINE} bytes")
            if time.monotonic() >= end:
                break
            sock.settimeout(max(0.01, min(0.5, end - time.monotonic())))
            try:
                chunk = sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:  # the phone dropped the stream
                break
            if not chunk:
                break
            buf += chunk
    return n
