r"""The phone-host bridge: authenticated bundle pushes and a telemetry stream.

The phone runs a :class:`BundleReceiver` (pure Python: ``socket``, ``hmac``,
``json``); the host runs ``phonebots deploy BUNDLE --to HOST`` (:func:`push_bundle`,
:func:`stream_telemetry`). One request per TCP connection, in UTF-8 JSON lines:

1. phone → host: ``{"bridge": "phonebots", "version": 1, "nonce": "<32 hex digits>"}``
2. host → phone, either a push, followed by exactly ``size`` bytes of bundle JSON::

       {"op": "push", "size": N, "mac": HMAC-SHA256(token, "push|<nonce>|<N>|<sha256 of the bytes>")}

   or a telemetry subscription::

       {"op": "telemetry", "mac": HMAC-SHA256(token, "telemetry|<nonce>")}

3. phone → host: ``{"ok": true, "hash": "<bundle content hash>"}`` or
   ``{"ok": false, "error": "<reason>"}``; after an accepted subscription, telemetry
   records as NDJSON lines (:mod:`hw.telemetry`) until either side closes.

The token never crosses the network: the MAC proves it, bound to this connection's
nonce (a recorded request cannot be replayed) and to the bundle's bytes (a changed
bundle fails). The phone refuses — and keeps its current bundle — a request with no
MAC or a wrong one, a header over 4 KB or not JSON, a size over the bundle limit
(1 MB, checked before any byte of the body is read), a body shorter than announced
within the timeout, and a body that is not a valid bundle (:func:`behaviours.
bundle_format.check_bundle`: schema, finite numbers, known layers, content hash).
An accepted bundle replaces the old one atomically (a temporary file, then
``os.replace``), so a crash mid-write never leaves half a bundle.

Use it on a network you trust or through ``adb forward``: the MAC authenticates, it
does not encrypt (a bundle holds no secrets).
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import secrets
import socket
import threading
from pathlib import Path

from behaviours.bundle_format import MAX_BYTES, BundleError, check_bundle

__all__ = ["BridgeError", "BundleReceiver", "push_bundle", "stream_telemetry", "mac_for", "MIN_TOKEN_CHARS"]

MIN_TOKEN_CHARS = 16
MAX_HEADER = 4096
DEFAULT_PORT = 8765


class BridgeError(RuntimeError):
    """A bridge request that failed or was refused."""


def _check_token(token) -> bytes:
    if not isinstance(token, str) or len(token) < MIN_TOKEN_CHARS:
        raise BridgeError(f"the token must be a string of at least {MIN_TOKEN_CHARS} characters")
    return token.encode("utf-8")


def mac_for(token: str, op: str, nonce: str, body: bytes | None = None) -> str:
    """The request's MAC (module docstring)."""
    if op == "push":
        msg = f"push|{nonce}|{len(body)}|{hashlib.sha256(body).hexdigest()}"
    else:
        msg = f"{op}|{nonce}"
    return hmac.new(_check_token(token), msg.encode(), hashlib.sha256).hexdigest()


def _read_line(sock: socket.socket, limit: int) -> bytes:
    buf = bytearray()
    while not buf.endswith(b"\n"):
        chunk = sock.recv(1)
        if not chunk:
            raise BridgeError("the connection closed mid-line")
        buf += chunk
        if len(buf) > limit:
            raise BridgeError(f"a header line over {limit} bytes")
    return bytes(buf[:-1])


def _read_exact(sock: socket.socket, n: int) -> bytes:
    buf = bytearray()
    while len(buf) < n:
        chunk = sock.recv(min(65536, n - len(buf)))
        if not chunk:
            raise BridgeError(f"the body ended after {len(buf)} of {n} bytes")
        buf += chunk
    return bytes(buf)


def _send_json(sock: socket.socket, obj: dict) -> None:
    sock.sendall((json.dumps(obj, separators=(",", ":")) + "\n").encode())


def _close_gracefully(conn: socket.socket, drain_s: float = 0.5, limit: int = MAX_BYTES + MAX_HEADER) -> None:
    """Close after the reply has left: stop sending, then read and discard what the
    client still sends (closing with unread bytes would reset the connection and could
    destroy the reply before the client reads it)."""
    try:
        conn.shutdown(socket.SHUT_WR)
        conn.settimeout(drain_s)
        seen = 0
        while seen < limit:
            chunk = conn.recv(65536)
            if not chunk:
                break
            seen += len(chunk)
    except OSError:
        pass
    conn.close()


def _reject_constant(name):
    raise BundleError(f"non-finite number {name}")


class BundleReceiver:
    """The phone's side: accept authenticated pushes into ``bundle_path`` and serve the
    telemetry stream. ``write(line)`` publishes one telemetry line to every subscriber
    (so a :class:`hw.telemetry.Telemetry` can stream into it); ``on_bundle(data)``, if
    given, is called with each accepted bundle before the reply (the phone restarts its
    loop there)."""

    def __init__(
        self,
        token: str,
        bundle_path,
        host: str = "127.0.0.1",
        port: int = DEFAULT_PORT,
        timeout_s: float = 5.0,
        on_bundle=None,
    ) -> None:
        self._key = _check_token(token)
        self.token = token
        self.bundle_path = Path(bundle_path)
        self.timeout_s = timeout_s
        self.on_bundle = on_bundle
        self.server = socket.create_server((host, port))
        self.port = self.server.getsockname()[1]
        self.accepted = 0
        self.refused: list[str] = []
        self._subscribers: list[socket.socket] = []
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop = False

    # -- serving -------------------------------------------------------------------
    def start(self) -> BundleReceiver:
        """Serve in a background thread."""
        self._thread = threading.Thread(target=self.serve_forever, name="phonebots-bridge", daemon=True)
        self._thread.start()
        return self

    def serve_forever(self) -> None:
        self.server.settimeout(0.2)
        while not self._stop:
            try:
                conn, _ = self.server.accept()
            except TimeoutError:
                continue
            except OSError:
                break
            self.handle(conn)

    def close(self) -> None:
        self._stop = True
        self.server.close()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        with self._lock:
            for s in self._subscribers:
                s.close()
            self._subscribers.clear()

    def _refuse(self, conn: socket.socket, reason: str) -> None:
        self.refused.append(reason)
        try:
            _send_json(conn, {"ok": False, "error": reason})
        except OSError:
            pass
        _close_gracefully(conn)

    def handle(self, conn: socket.socket) -> None:
        """One request (module docstring)."""
        conn.settimeout(self.timeout_s)
        nonce = secrets.token_hex(16)
        try:
            _send_json(conn, {"bridge": "phonebots", "version": 1, "nonce": nonce})
            line = _read_line(conn, MAX_HEADER)
            try:
                head = json.loads(line.decode("utf-8"))
            except (UnicodeDecodeError, ValueError, RecursionError):
                return self._refuse(conn, "the header is not JSON")
            if not isinstance(head, dict) or head.get("op") not in ("push", "telemetry"):
                return self._refuse(conn, "the header must be a JSON object with op 'push' or 'telemetry'")
            mac = head.get("mac")
            if not isinstance(mac, str):
                return self._refuse(conn, "unauthenticated: no mac")
            if head["op"] == "telemetry":
                want = hmac.new(self._key, f"telemetry|{nonce}".encode(), hashlib.sha256).hexdigest()
                if not hmac.compare_digest(mac, want):
                    return self._refuse(conn, "unauthenticated: wrong mac")
                _send_json(conn, {"ok": True})
                conn.settimeout(None)
                with self._lock:
                    self._subscribers.append(conn)
                return None
            size = head.get("size")
            if isinstance(size, bool) or not isinstance(size, int) or size < 0:
                return self._refuse(conn, "size must be a non-negative integer")
            if size > MAX_BYTES:
                return self._refuse(conn, f"a bundle of {size} bytes is over the limit of {MAX_BYTES}")
            body = _read_exact(conn, size)
            want = hmac.new(
                self._key, f"push|{nonce}|{size}|{hashlib.sha256(body).hexdigest()}".encode(), hashlib.sha256
            ).hexdigest()
            if not hmac.compare_digest(mac, want):
                return self._refuse(conn, "unauthenticated: wrong mac")
            try:
                data = json.loads(body.decode("utf-8"), parse_constant=_reject_constant)
                check_bundle(data)
            except BundleError as exc:
                return self._refuse(conn, f"invalid bundle: {exc}")
            except (UnicodeDecodeError, ValueError, RecursionError) as exc:
                return self._refuse(conn, f"invalid bundle: not JSON ({exc.__class__.__name__})")
            self._replace(body)
            self.accepted += 1
            # hand the bundle over before answering: a pusher that reads "ok" knows the
            # receiver has it (the phone's callback only signals its loop to restart)
            if self.on_bundle is not None:
                self.on_bundle(data)
            _send_json(conn, {"ok": True, "hash": data.get("hash", "")})
            conn.close()
        except (BridgeError, OSError) as exc:
            self._refuse(conn, str(exc) or exc.__class__.__name__)
        return None

    def _replace(self, body: bytes) -> None:
        tmp = self.bundle_path.with_name(f".{self.bundle_path.name}.{secrets.token_hex(4)}.tmp")
        with open(tmp, "wb") as fh:
            fh.write(body)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, self.bundle_path)

    # -- telemetry -----------------------------------------------------------------
    def write(self, line: str) -> None:
        data = line.encode()
        with self._lock:
            alive = []
            for s in self._subscribers:
                try:
                    s.sendall(data)
                    alive.append(s)
                except OSError:
                    s.close()
            self._subscribers = alive

    @property
    def subscribers(self) -> int:
        with self._lock:
            return len(self._subscribers)


def _connect(host: str, port: int, timeout_s: float) -> tuple[socket.socket, str]:
    try:
        sock = socket.create_connection((host, port), timeout=timeout_s)
    except OSError as exc:
        raise BridgeError(f"cannot connect to {host}:{port}: {exc}") from None
    try:
        hello = json.loads(_read_line(sock, MAX_HEADER).decode("utf-8"))
    except (BridgeError, OSError, ValueError, UnicodeDecodeError) as exc:
        sock.close()
        raise BridgeError(f"{host}:{port} is not a phonebots bridge ({exc})") from None
    nonce = hello.get("nonce") if isinstance(hello, dict) else None
    if not (isinstance(hello, dict) and hello.get("bridge") == "phonebots" and isinstance(nonce, str)):
        sock.close()
        raise BridgeError(f"{host}:{port} is not a phonebots bridge")
    return sock, nonce


def _reply(sock: socket.socket) -> dict:
    try:
        reply = json.loads(_read_line(sock, MAX_HEADER).decode("utf-8"))
    except (BridgeError, OSError, ValueError, UnicodeDecodeError) as exc:
        raise BridgeError(f"no valid reply from the phone ({exc})") from None
    if not isinstance(reply, dict):
        raise BridgeError("no valid reply from the phone")
    if not reply.get("ok"):
        raise BridgeError(f"the phone refused: {reply.get('error', 'no reason given')}")
    return reply


def push_bundle(host: str, port: int, token: str, body: bytes, timeout_s: float = 5.0) -> dict:
    """Push a bundle's bytes; the phone's reply (raises :class:`BridgeError` if refused)."""
    _check_token(token)
    sock, nonce = _connect(host, port, timeout_s)
    with sock:
        try:
            _send_json(sock, {"op": "push", "size": len(body), "mac": mac_for(token, "push", nonce, body)})
            sock.sendall(body)
        except OSError:
            pass  # the phone stopped reading: its reply says why
        return _reply(sock)


def stream_telemetry(host: str, port: int, token: str, out, seconds: float, timeout_s: float = 5.0) -> int:
    """Subscribe and copy telemetry lines to ``out`` (a text file) for ``seconds``;
    returns the number of lines."""
    import time

    _check_token(token)
    sock, nonce = _connect(host, port, timeout_s)
    n = 0
    with sock:
        _send_json(sock, {"op": "telemetry", "mac": mac_for(token, "telemetry", nonce)})
        _reply(sock)
        end = time.monotonic() + seconds
        buf = b""
        while time.monotonic() < end:
            sock.settimeout(max(0.01, min(0.5, end - time.monotonic())))
            try:
                chunk = sock.recv(65536)
            except TimeoutError:
                continue
            if not chunk:
                break
            buf += chunk
            *lines, buf = buf.split(b"\n")
            for line in lines:
                out.write(line.decode("utf-8", errors="replace") + "\n")
                n += 1
    return n
