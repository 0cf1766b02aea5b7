"""Hostile clients (and a hostile phone) against the bridge, on loopback.

Each test attacks a live :class:`hw.bridge.BundleReceiver` and asserts, during and after
the attack, that a correct push succeeds within ``PUSH_WITHIN_S``; the telemetry test
also runs a control loop at 200 Hz and bounds its ``write()`` calls and tick periods
while stalled subscribers exist (``WRITE_MAX_S``, ``WRITE_WALL_MAX_S``). The receivers
use short deadlines (header 1 s, body 1 s + size at 2000 B/s, drain 0.2 s) so the file
runs in about 20 s.

Each test counts the hostile inputs it tried, the crashes (the serving thread dead, or
an unexpected exception that the bridge logged) and the wrong acceptances (a hostile
input answered ``ok``, or more bundles accepted than correct pushes made), asserts the
last two are zero, and records the counts as junit properties (``--junitxml``); it
prints nothing.
"""

import hashlib
import hmac
import io
import json
import os
import select
import socket
import statistics
import struct
import threading
import time

import numpy as np
import pytest

from arena.scenario import FROZEN_BALANCE
from behaviours.bundle import bundle_dict
from hw import bridge

TOKEN = "correct horse battery staple"
GOOD = json.dumps(bundle_dict([("balance", list(FROZEN_BALANCE), {})])).encode()
GOOD_HASH = json.loads(GOOD)["hash"]
OLD = b'{"old": "bundle"}'
HEADER_S = 1.0  # the receivers' header deadline
MIN_RATE = 2000.0  # B/s: a 1000-byte body is due 1.5 s after its header
DRAIN_S = 0.2  # how long a refused connection is drained
PUSH_WITHIN_S = 2.0  # a correct push, under attack, on a loaded 2-core machine
# write(): at most 1% of the calls over WRITE_MAX_S of their own time (the wall clock less
# the time the kernel kept the thread waiting for a CPU); none over WRITE_WALL_MAX_S on the
# wall clock. A write that waited on a stalled subscriber would wait its 3 s send timeout.
# Why not "none over 5 ms": on this loaded 2-core VM, ~1 run in 50 shows one call stretched
# past 5 ms by what the guest cannot see (hypervisor steal, a GIL holder preempted).
WRITE_MAX_S = 0.005
WRITE_WALL_MAX_S = 0.100
HEX = "0" * 64


class Harness:
    """A receiver under attack and the tally of what happened to it."""

    def __init__(self, rx) -> None:
        self.rx = rx
        self.inputs = self.wrong = self.pushes = 0
        self.push_s: list[float] = []
        self.write_s = self.write_own_s = 0.0
        self.failures: list[str] = []  # from background threads
        self._lock = threading.Lock()

    def push(self) -> float:
        """A correct push; its latency (asserted below PUSH_WITHIN_S)."""
        t = time.monotonic()
        reply = bridge.push_bundle("127.0.0.1", self.rx.port, TOKEN, GOOD, timeout_s=PUSH_WITHIN_S)
        dt = time.monotonic() - t
        assert reply == {"ok": True, "hash": GOOD_HASH}
        with self._lock:
            self.pushes += 1
            self.push_s.append(dt)
        assert dt < PUSH_WITHIN_S, f"a correct push took {dt:.2f} s"
        return dt

    def pushing(self, stop: threading.Event, every_s: float = 0.25) -> threading.Thread:
        """Push every ``every_s`` until ``stop`` (in a thread; failures collected)."""

        def run():
            while not stop.is_set():
                try:
                    self.push()
                except Exception as exc:  # noqa: BLE001 - reported by finish()
                    self.failures.append(f"a push failed: {exc!r}")
                stop.wait(every_s)

        t = threading.Thread(target=run, daemon=True)
        t.start()
        return t

    def refused(self, reply: dict, expect: str = "") -> None:
        """Tally one hostile input's reply: it must be a refusal containing ``expect``."""
        with self._lock:
            self.inputs += 1
            if reply.get("ok") is True:
                self.wrong += 1
        assert reply.get("ok") is False and set(reply) == {"ok", "error"}, reply
        assert expect in reply["error"], (expect, reply["error"])

    @property
    def crashes(self) -> int:
        return (not self.rx.alive) + self.rx.errors

    def finish(self, record_property) -> None:
        self.push()  # after the attack
        self.wrong += max(0, self.rx.accepted - self.pushes)
        for name, value in [
            ("inputs", self.inputs),
            ("crashes", self.crashes),
            ("wrong_acceptances", self.wrong),
            ("pushes", self.pushes),
            ("worst_push_s", round(max(self.push_s), 4)),
            ("worst_write_ms", round(self.write_s * 1e3, 4)),
            ("worst_write_own_ms", round(self.write_own_s * 1e3, 4)),
        ]:
            record_property(name, value)
        assert not self.failures, self.failures
        assert self.crashes == 0 and self.wrong == 0
        assert self.rx.accepted == self.pushes and self.rx.got == [GOOD_HASH] * self.pushes
        assert self.rx.bundle_path.read_bytes() == GOOD
        assert not list(self.rx.bundle_path.parent.glob(".*.tmp"))


@pytest.fixture
def make(tmp_path):
    made = []

    def build(**kw) -> Harness:
        path = tmp_path / f"bundle{len(made)}.json"
        path.write_bytes(OLD)
        got = []
        opts = dict(timeout_s=HEADER_S, min_rate_bps=MIN_RATE, drain_s=DRAIN_S, send_timeout_s=1.0) | kw
        rx = bridge.BundleReceiver(TOKEN, path, port=0, on_bundle=lambda d: got.append(d["hash"]), **opts).start()
        rx.got = got
        made.append(rx)
        return Harness(rx)

    yield build
    for rx in made:
        rx.close()


def _hello(s: socket.socket) -> dict:
    return json.loads(s.makefile("rb").readline())


def _line(s: socket.socket, timeout_s: float = 3.0) -> dict:
    s.settimeout(timeout_s)
    buf = b""
    while not buf.endswith(b"\n"):
        try:
            chunk = s.recv(1)
        except OSError:
            break
        if not chunk:
            break
        buf += chunk
    return json.loads(buf) if buf else {}


def _send(rx, data, shut: bool = True) -> dict:
    """Send ``data`` after the hello (a callable gets the nonce); the phone's reply."""
    with socket.create_connection(("127.0.0.1", rx.port), timeout=3.0) as s:
        nonce = _line(s)["nonce"]
        try:
            s.sendall(data(nonce) if callable(data) else data)
            if shut:
                s.shutdown(socket.SHUT_WR)
        except OSError:
            pass
        return _line(s)


def _header(**fields) -> bytes:
    return json.dumps(fields).encode() + b"\n"


def _authentic(size: int, digest: str):
    """A push header with the right MAC for ``size`` bytes hashing to ``digest``."""

    def make(nonce: str) -> bytes:
        mac = hmac.new(TOKEN.encode(), f"push|{nonce}|{size}|{digest}".encode(), hashlib.sha256).hexdigest()
        return _header(op="push", size=size, sha256=digest, mac=mac)

    return make


def _authentic_body(body: bytes):
    return lambda nonce: _authentic(len(body), hashlib.sha256(body).hexdigest())(nonce) + body


def _raw_header(text: str) -> bytes:
    return text.encode() + b"\n"


# (what is sent after the hello, a substring the refusal must contain)
FIELD_CASES = [
    # the probe's killer: non-ASCII text in the MAC (hmac.compare_digest raised TypeError)
    (_header(op="push", size=5, sha256=HEX, mac="é" * 64) + b"hello", "$.mac"),
    (_header(op="telemetry", mac="é" * 64), "$.mac"),
    (_raw_header('{"op": "push", "size": 5, "sha256": "' + HEX + '", "mac": "' + "é" * 64 + '"}'), "$.mac"),
    (_header(op="push", size=5, sha256=HEX, mac="٠" * 64), "$.mac"),  # Arabic-Indic digits: str.isdigit is True
    (_header(op="push", size=5, sha256=HEX, mac="ａ" * 64), "$.mac"),  # fullwidth a
    (_header(op="push", size=5, sha256=HEX, mac="A" * 64), "$.mac"),  # upper case is not what hexdigest gives
    (_header(op="push", size=5, sha256=HEX, mac=HEX + "\n"), "$.mac"),
    (_header(op="push", size=5, sha256=HEX, mac=HEX[:63]), "$.mac"),
    (_raw_header('{"op": "push", "size": 5, "sha256": "' + HEX + '", "mac": "\\ud800' + "0" * 63 + '"}'), "$.mac"),
    (_header(op="push", size=5, sha256=HEX, mac="a" * 3900), "$.mac"),
    (_header(op="push", size=5, sha256=HEX, mac=0), "$.mac"),
    (_header(op="push", size=5, sha256=HEX, mac=None), "$.mac"),
    (_header(op="push", size=5, sha256=HEX, mac=True), "$.mac"),
    (_header(op="push", size=5, sha256=HEX, mac=[HEX]), "$.mac"),
    (_header(op="push", size=5, sha256=HEX, mac={"a": HEX}), "$.mac"),
    (_header(op="telemetry", mac=12345), "$.mac"),
    (_header(op="telemetry"), "no mac"),
    # sizes
    (_header(op="push", size=True, sha256=HEX, mac=HEX), "$.size"),
    (_header(op="push", size=False, sha256=HEX, mac=HEX), "$.size"),
    (_header(op="push", size=5.0, sha256=HEX, mac=HEX), "$.size"),
    (_header(op="push", size="5", sha256=HEX, mac=HEX), "$.size"),
    (_header(op="push", size=None, sha256=HEX, mac=HEX), "$.size"),
    (_header(op="push", size=[5], sha256=HEX, mac=HEX), "$.size"),
    (_header(op="push", sha256=HEX, mac=HEX), "$.size: missing"),
    (_header(op="push", size=-1, sha256=HEX, mac=HEX), "$.size"),
    (_header(op="push", size=-(2**53), sha256=HEX, mac=HEX), "$.size"),
    (_header(op="push", size=1_000_001, sha256=HEX, mac=HEX), "$.size"),
    (_header(op="push", size=2**53 + 1, sha256=HEX, mac=HEX), "$.size"),
    (_header(op="push", size=2**63, sha256=HEX, mac=HEX), "$.size"),
    (_raw_header('{"op": "push", "size": 1' + "0" * 400 + f', "sha256": "{HEX}", "mac": "{HEX}"}}'), "$.size"),
    (_raw_header('{"op": "push", "size": 1e400, "sha256": "' + HEX + '", "mac": "' + HEX + '"}'), "$.size"),
    (_raw_header('{"op": "push", "size": NaN, "sha256": "' + HEX + '", "mac": "' + HEX + '"}'), "$.size"),
    (_raw_header('{"op": "push", "size": -Infinity, "sha256": "' + HEX + '", "mac": "' + HEX + '"}'), "$.size"),
    # digests, ops, fields
    (_header(op="push", size=5, mac=HEX), "$.sha256"),
    (_header(op="push", size=5, sha256="é" * 64, mac=HEX), "$.sha256"),
    (_header(op="push", size=5, sha256="g" * 64, mac=HEX), "$.sha256"),
    (_header(op="push", size=5, sha256=5, mac=HEX), "$.sha256"),
    (_header(op="püsh", size=5, sha256=HEX, mac=HEX), "$.op"),
    (_header(op=["push"], size=5, sha256=HEX, mac=HEX), "$.op"),
    (_header(op=None, mac=HEX), "$.op"),
    (_header(size=5, mac=HEX), "$.op"),
    (_header(op="format_disk", mac=HEX), "$.op"),
    (_header(op="push", size=5, sha256=HEX, mac=HEX, admin=True), "$.admin: not a field"),
    (_header(op="telemetry", mac=HEX, size=5), "$.size: not a field"),
    (_header(**{"op": "telemetry", "mac": HEX, "ключ": 1}), "not a field"),
    (_raw_header('{"op": "telemetry", "op": "push", "mac": "' + HEX + '"}'), "repeats the key 'op'"),
    # not an object, not JSON, not UTF-8, too deep, too long
    (b"[1, 2, 3]\n", "must be a JSON object"),
    (b'"push"\n', "must be a JSON object"),
    (b"42\n", "must be a JSON object"),
    (b"null\n", "must be a JSON object"),
    (b"\n", "not JSON"),
    (b"\x00" * 100 + b"\n", "not JSON"),
    (b"\xff\xfe{}\n", "not UTF-8"),
    (b"\xc0\xaf\n", "not UTF-8"),  # an overlong encoding of '/'
    (b'{"op": "\xed\xa0\x80"}\n', "not UTF-8"),  # an encoded surrogate
    (b"[" * 2000 + b"]" * 2000 + b"\n", "nested"),
    (b'{"op": {"a": {"b": 1}}}\n', "nested"),
    (b'{"op": "push", "size": 5, ' + b" " * 5000 + b"}\n", "over 4096"),
    (b"x" * 20000, "over 4096"),
    (b'{"op": "push"', "closed mid-line"),
    # well-formed, but not the token's
    (_header(op="push", size=5, sha256=HEX, mac=HEX) + b"hello", "wrong mac"),
    (_header(op="push", size=1_000_000, sha256=HEX, mac=HEX), "wrong mac"),  # refused before any body byte
    (_header(op="telemetry", mac="f" * 64), "wrong mac"),
    (lambda nonce: _authentic(5, HEX)("0" * 32), "wrong mac"),  # the MAC for another nonce: a replay
    # authenticated, but the body is not what the header says, or not a bundle
    (lambda nonce: _authentic(len(GOOD), HEX)(nonce) + GOOD, "does not match the header's sha256"),
    (lambda nonce: _authentic(5, hashlib.sha256(b"hello").hexdigest())(nonce) + b"hel", "ended after 3 of 5"),
    (_authentic_body(b'{"format": NaN}'), "invalid bundle"),
    (_authentic_body(b'{"a": 1, "a": 2}'), "invalid bundle: repeats the key 'a'"),
    (_authentic_body(b"[" * 100 + b"]" * 100), "invalid bundle: nested"),
    (_authentic_body(b"\xff" * 10), "invalid bundle: not UTF-8"),
    (_authentic_body(b'{"n": 1' + b"0" * 500 + b"}"), "invalid bundle"),
    (_authentic_body(GOOD.replace(b"7694.0", b"9694.0")), "invalid bundle: hash does not match"),
    (_authentic_body(b""), "invalid bundle"),
]


def test_garbage_and_hostile_fields_are_refused_naming_the_field(make, record_property):
    h = make()
    rng = np.random.default_rng(20240607)
    garbage = []
    for k in range(150):  # random bytes, with and without a newline, some of them long
        n = int(rng.integers(0, 6000 if k % 10 == 0 else 300))
        data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        garbage.append((data + b"\n" if k % 2 else data, ""))
    for k, (data, expect) in enumerate(FIELD_CASES + garbage):
        h.refused(_send(h.rx, data), expect)
        assert h.rx.alive, f"the bridge died on input {k}: {data!r:.200}"
        if k % 15 == 0:
            h.push()
    assert h.rx.bundle_path.read_bytes() == GOOD and h.rx.refusals >= h.inputs
    h.finish(record_property)


def _drip(rx, data: bytes, every_s: float, authentic: bool = False) -> tuple[float, dict]:
    """Send ``data`` one byte every ``every_s`` after the hello (after an authentic
    header if asked) until the phone answers; seconds from the drip's start, the reply."""
    with socket.create_connection(("127.0.0.1", rx.port), timeout=3.0) as s:
        nonce = _line(s)["nonce"]
        if authentic:
            s.sendall(_authentic(len(data), hashlib.sha256(data).hexdigest())(nonce))
        t0 = time.monotonic()
        for byte in data:
            try:
                s.send(bytes([byte]))
            except OSError:
                break
            if select.select([s], [], [], every_s)[0]:
                break
        return time.monotonic() - t0, _line(s)


def _drip_after_refusal(rx, every_s: float, stop: threading.Event) -> tuple[float, dict]:
    """Be refused, then keep sending a byte every ``every_s``; seconds from the refusal
    until the phone closes (a send fails: the phone's half-close after its reply is not
    the end), or ``stop``; the refusal."""
    with socket.create_connection(("127.0.0.1", rx.port), timeout=3.0) as s:
        _line(s)
        s.sendall(b"nonsense\n")
        reply = _line(s)
        t0 = time.monotonic()
        while not stop.is_set() and time.monotonic() - t0 < 3.0:
            try:
                s.send(b"x")
            except OSError:
                break
            time.sleep(every_s)
        return time.monotonic() - t0, reply


def test_drippers_are_cut_at_their_deadline_and_hold_no_push_back(make, record_property):
    """Header drippers (4 B/s: a per-byte timeout would never fire; one at 1 B/s), a
    token holder dripping its body, and one that goes on dripping after its refusal
    (10 B/s): each is cut at its request's deadline, not later, while pushes go through."""
    h = make()
    stop = threading.Event()
    cut: list[tuple[str, float, dict]] = []

    def dripper(kind: str, every_s: float):
        while not stop.is_set():
            try:
                if kind == "header":
                    dt, reply = _drip(h.rx, b'{"op": "push", "size": 5, "mac": "' + b"0" * 60, every_s)
                elif kind == "body":
                    dt, reply = _drip(h.rx, b"x" * 1000, every_s, authentic=True)
                else:
                    dt, reply = _drip_after_refusal(h.rx, every_s, stop)
                cut.append((kind, dt, reply))
            except Exception as exc:  # noqa: BLE001 - reported below
                h.failures.append(f"a dripper failed: {exc!r}")

    threads = [threading.Thread(target=dripper, args=a, daemon=True) for a in
               [("header", 0.25), ("header", 0.25), ("header", 1.0), ("body", 0.25), ("drain", 0.1)]]  # fmt: skip
    for t in threads:
        t.start()
    pusher = h.pushing(stop)
    time.sleep(3.2)
    stop.set()
    for t in [*threads, pusher]:
        t.join(timeout=5.0)
    limit_s = {"header": HEADER_S, "body": HEADER_S + 1000 / MIN_RATE, "drain": DRAIN_S}
    kinds = {"header": 0, "body": 0, "drain": 0}
    for kind, dt, reply in cut:
        h.refused(reply, "not JSON" if kind == "drain" else "did not arrive within")
        kinds[kind] += 1
        assert dt < limit_s[kind] + 0.75, (kind, dt)  # a deadline, not per byte
    assert kinds["header"] >= 6 and kinds["body"] >= 1 and kinds["drain"] >= 2 and len(h.push_s) >= 5
    h.finish(record_property)


def test_a_flood_beyond_the_bound(make, record_property):
    """40 idle connections at once against a bound of 8: the oldest idle ones are dropped
    with a busy line, never more than 8 are served, a push goes through meanwhile. Then
    8 token holders slow-pushing (not evictable) fill the bound: the next connection gets
    the one-line busy refusal; then the connect-and-reset flood."""
    h = make(max_connections=8)
    flood = [socket.create_connection(("127.0.0.1", h.rx.port), timeout=3.0) for _ in range(40)]
    try:
        time.sleep(0.1)
        assert h.rx.active <= 8
        h.push()  # during the flood
        assert h.rx.active <= 8
        busy = 0
        for s in flood:  # each got a hello, then busy (dropped) or its header's deadline; or busy at once
            first = _line(s)
            reply = _line(s) if "nonce" in first else first
            h.refused(reply, "busy: " if "nonce" not in first else "")
            busy += reply["error"].startswith("busy: ")
        assert busy >= 40 - 8  # every connection beyond the bound was told so
    finally:
        for s in flood:
            s.close()

    # the bound full of authenticated slow pushes: a clear one-line refusal instead of the hello
    slow = []
    for _ in range(8):
        s = socket.create_connection(("127.0.0.1", h.rx.port), timeout=3.0)
        s.sendall(_authentic(1000, HEX)(_line(s)["nonce"]) + b"x")
        slow.append(s)
    deadline = time.monotonic() + 1.0
    while h.rx.phases != {"body": 8}:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    with socket.create_connection(("127.0.0.1", h.rx.port), timeout=3.0) as s:
        first = s.makefile("rb").readline()
    assert first.endswith(b"\n") and first.count(b"\n") == 1
    h.refused(json.loads(first), "busy: 8 requests in progress")
    with pytest.raises(bridge.BridgeError, match="the phone refused: busy"):
        bridge.push_bundle("127.0.0.1", h.rx.port, TOKEN, GOOD, timeout_s=PUSH_WITHIN_S)
    h.inputs += 1
    for s in slow:  # each is cut at its body's deadline, then pushes go through again
        h.refused(_line(s), "the body did not arrive within")
        s.close()
    h.push()

    # connect-and-reset and connect-and-close floods, while pushing
    stop = threading.Event()
    pusher = h.pushing(stop, every_s=0.1)
    for k in range(300):
        s = socket.socket()
        if k % 2:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))  # RST on close
        s.connect(("127.0.0.1", h.rx.port))
        s.close()
        h.inputs += 1
    time.sleep(0.3)
    stop.set()
    pusher.join(timeout=5.0)
    h.finish(record_property)


def _within(fn, seconds: float, what: str) -> None:
    """Run ``fn`` in a thread; fail (rather than hang) if it does not end in ``seconds``."""
    t = threading.Thread(target=fn, daemon=True)
    t.start()
    t.join(timeout=seconds)
    assert not t.is_alive(), what


def _stalled_subscriber(rx) -> socket.socket:
    """A subscriber with a tiny receive window that never reads after the reply."""
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    s.connect(("127.0.0.1", rx.port))
    nonce = _line(s)["nonce"]
    s.sendall(_header(op="telemetry", mac=bridge.mac_for(TOKEN, "telemetry", nonce)))
    assert _line(s) == {"ok": True}
    return s


def test_stalled_subscribers_never_hold_the_control_loop(make, record_property):
    """Two subscribers that never read (their send buffers filled by a burst), one that
    reads, one beyond the bound: a control loop writing at 200 Hz for 1.5 s never waits
    (each write() under WRITE_MAX_S, the tick period kept), pushes go through, the
    stalled ones are dropped after the send timeout, the reader keeps every line."""
    send_timeout_s = 3.0  # longer than the loop, so the stalled subscribers exist throughout
    h = make(max_subscribers=3, telemetry_queue=200, send_timeout_s=send_timeout_s)
    rx = h.rx
    stalled = [_stalled_subscriber(rx) for _ in range(2)]
    out = io.StringIO()
    reader = threading.Thread(
        target=lambda: bridge.stream_telemetry("127.0.0.1", rx.port, TOKEN, out, 5.0), daemon=True
    )
    reader.start()
    deadline = time.monotonic() + 2.0
    while rx.subscribers < 3:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    with socket.create_connection(("127.0.0.1", rx.port), timeout=3.0) as s:  # beyond the bound
        s.sendall(_header(op="telemetry", mac=bridge.mac_for(TOKEN, "telemetry", _line(s)["nonce"])))
        h.refused(_line(s), "busy: 3 telemetry subscribers")

    def burst():  # fill the stalled ones' socket buffers
        line = json.dumps({"burst": "x" * 16000}) + "\n"
        t = time.monotonic()
        while sum(x["dropped_lines"] > 0 for x in rx.subscriber_stats) < 2:  # overflows once its sender is stuck
            if time.monotonic() - t > 3.0:
                return
            rx.write(line)
            time.sleep(0.0005)

    _within(burst, 5.0, "the burst is stuck in write()")
    assert sum(x["dropped_lines"] > 0 for x in rx.subscriber_stats) == 2, "the burst filled no buffers"
    t_stuck = time.monotonic()

    stop = threading.Event()
    pusher = h.pushing(stop, every_s=0.3)
    ticks, writes, own = [], [], []

    def control_loop():  # the phone's 200 Hz loop, absolute schedule
        waited = _CpuWaitClock()
        dt = 0.005
        nxt = time.perf_counter()
        for k in range(300):
            nxt += dt
            while (now := time.perf_counter()) < nxt:
                time.sleep(max(0.0, nxt - now - 0.0005))
            ticks.append(now)
            line = json.dumps({"t": k * dt, "theta": 0.01, "u_L": 100, "u_R": 100, "stopped": ""}) + "\n"
            w0 = waited()
            t0 = time.perf_counter()
            rx.write(line)
            t1 = time.perf_counter()
            writes.append(t1 - t0)
            own.append(t1 - t0 - (waited() - w0))
        waited.close()

    _within(control_loop, 10.0, "the control loop is stuck in write()")
    assert rx.subscribers == 3  # the stalled subscribers existed throughout the loop
    stop.set()
    pusher.join(timeout=5.0)

    h.write_s, h.write_own_s = max(writes), max(own)
    periods = np.diff(ticks)
    slow = sum(x > WRITE_MAX_S for x in own)
    assert slow <= len(own) // 100, f"{slow} writes over {WRITE_MAX_S * 1e3:g} ms of their own time"
    assert h.write_s < WRITE_WALL_MAX_S, f"a write() took {h.write_s * 1e3:.2f} ms"
    assert statistics.median(writes) < 2e-4
    # the tick period: 5 ms at the median, within two periods 95% of the time, never 0.1 s
    assert 0.0045 < float(np.median(periods)) < 0.0055
    assert float(np.percentile(periods, 95)) < 0.010 and float(periods.max()) < 0.100

    while rx.subscribers > 1:  # the stalled ones go after their send timeout
        assert time.monotonic() - t_stuck < send_timeout_s + 1.5, "a stalled subscriber was never dropped"
        time.sleep(0.05)
    assert rx.dropped_subscribers == 2
    for s in stalled:  # a dropped subscriber's connection is closed: reading it reaches the end
        s.settimeout(2.0)
        try:
            while s.recv(1 << 20):
                pass
        except ConnectionResetError:
            pass
        s.close()
    h.inputs += 2 + 1
    reader.join(timeout=12.0)
    ts = [json.loads(x)["t"] for x in out.getvalue().splitlines() if '"t"' in x]
    assert ts == [k * 0.005 for k in range(300)]  # the reader missed none of the loop's lines
    h.finish(record_property)


class _CpuWaitClock:
    """A clock (s) of the time the calling thread was runnable but kept waiting for a CPU
    (Linux schedstat's run delay); zero where the kernel does not say."""

    def __init__(self) -> None:
        try:
            self.fd = os.open("/proc/thread-self/schedstat", os.O_RDONLY)
            self()
        except OSError:
            self.fd = None

    def __call__(self) -> float:
        return 0.0 if self.fd is None else int(os.pread(self.fd, 100, 0).split()[1]) * 1e-9

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)


class _FakePhone:
    """A hostile phone: plays ``script(conn)`` to each connection."""

    def __init__(self, script) -> None:
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.script = script
        threading.Thread(target=self._run, daemon=True).start()

    def _run(self):
        with self.server:
            conn, _ = self.server.accept()
            with conn:
                try:
                    self.script(conn)
                    conn.settimeout(4.0)
                    while conn.recv(65536):
                        pass
                except OSError:
                    pass


NONCE = "0123456789abcdef" * 2
HELLO = json.dumps({"bridge": "phonebots", "version": 1, "nonce": NONCE}).encode() + b"\n"


def _drip_bytes(data: bytes, every_s: float):
    def script(conn):
        for byte in data:
            conn.sendall(bytes([byte]))
            time.sleep(every_s)

    return script


def _hello_then(reply: bytes):
    def script(conn):
        conn.sendall(HELLO)
        conn.settimeout(3.0)
        conn.recv(65536)
        conn.sendall(reply)

    return script


PHONE_CASES = [
    (lambda conn: time.sleep(3.0), "no complete line in time"),  # silent
    (_drip_bytes(HELLO, 0.2), "no complete line in time"),
    (lambda conn: conn.sendall(b"hello there\n"), "not JSON"),
    (lambda conn: conn.sendall(b"x" * 10000), "over 4096"),
    (lambda conn: conn.sendall(b"[" * 3000 + b"\n"), "nested"),
    (lambda conn: conn.sendall(b'{"bridge": "phonebots", "version": 1, "nonce": "' + "é".encode() * 32 + b'"}\n'),
     "$.nonce"),  # fmt: skip
    (lambda conn: conn.sendall(b'{"bridge": "phonebots", "version": true, "nonce": "' + NONCE.encode() + b'"}\n'),
     "version True"),  # fmt: skip
    (lambda conn: conn.sendall(b'{"bridge": "other", "version": 1, "nonce": "' + NONCE.encode() + b'"}\n'),
     "not a phonebots bridge"),  # fmt: skip
    (lambda conn: conn.sendall(b'{"bridge": "phonebots", "version": 1, "nonce": 5, "nonce": 6}\n'), "repeats"),
    (lambda conn: conn.sendall(b'{"bridge": "phonebots", "version": 1e999, "nonce": "x"}\n'), "non-finite"),
    (_hello_then(b""), "no complete line in time"),
    (_hello_then(b'{"ok": tr'), "no complete line in time"),
    (_hello_then(b'{"ok": "yes"}\n'), "$.ok"),
    (_hello_then(b'{"ok": true, "hash": 5}\n'), "$.hash"),
    (_hello_then(b'{"ok": false, "error": 5}\n'), "$.error"),
    (_hello_then(b'{"ok": true, "ok": false}\n'), "repeats"),
    (_hello_then(b'{"ok": true, "hash": "a", "admin": 1}\n'), "$.admin"),
    (_hello_then(b'{"hash": "a"}\n'), "$.ok: missing"),
    (_hello_then(b"[true]\n"), "must be a JSON object"),
    (_hello_then(b'{"ok": true, "hash": 1' + b"0" * 100 + b"}\n"), "beyond"),
]


def test_a_hostile_phone_cannot_hang_or_fool_the_host(record_property):
    inputs = wrong = 0
    for script, expect in PHONE_CASES:
        phone = _FakePhone(script)
        t = time.monotonic()
        try:
            bridge.push_bundle("127.0.0.1", phone.port, TOKEN, GOOD, timeout_s=1.0)
            wrong += 1
        except bridge.BridgeError as exc:
            assert expect in str(exc), (expect, str(exc))
        inputs += 1
        assert time.monotonic() - t < 2.0 + 0.5  # the hello's and the reply's deadlines, not per byte
    endless = _FakePhone(_hello_then(b'{"ok": true}\n' + b"x" * 200000))
    with pytest.raises(bridge.BridgeError, match="telemetry line over"):
        bridge.stream_telemetry("127.0.0.1", endless.port, TOKEN, io.StringIO(), 3.0, timeout_s=1.0)
    inputs += 1
    for name, value in [("inputs", inputs), ("crashes", 0), ("wrong_acceptances", wrong)]:
        record_property(name, value)
    assert wrong == 0
