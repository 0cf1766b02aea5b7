import hashlib
import io
import json
import socket
import threading

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from arena.scenario import FROZEN_BALANCE
from behaviours.bundle import bundle_dict
from hw import bridge

TOKEN = "correct horse battery staple"
GOOD = json.dumps(bundle_dict([("balance", list(FROZEN_BALANCE), {})])).encode()
OLD = b'{"old": "bundle"}'


@pytest.fixture
def receiver(tmp_path):
    path = tmp_path / "bundle.json"
    path.write_bytes(OLD)
    got = []
    rx = bridge.BundleReceiver(TOKEN, path, port=0, timeout_s=1.0, on_bundle=got.append).start()
    rx.got = got
    yield rx
    rx.close()


def _raw(rx, header: bytes, body: bytes = b"", close_early=False) -> dict:
    with socket.create_connection(("127.0.0.1", rx.port), timeout=3.0) as s:
        hello = json.loads(s.makefile("rb").readline())
        s.sendall(header.replace(b"NONCE", hello["nonce"].encode()) + body)
        if close_early:
            s.shutdown(socket.SHUT_WR)
        return json.loads(s.makefile("rb").readline() or b"{}")


def test_an_authenticated_push_replaces_the_bundle(receiver):
    reply = bridge.push_bundle("127.0.0.1", receiver.port, TOKEN, GOOD)
    assert reply["ok"] and reply["hash"] == json.loads(GOOD)["hash"]
    assert receiver.bundle_path.read_bytes() == GOOD and receiver.accepted == 1
    assert receiver.got[0]["hash"] == reply["hash"]
    assert not list(receiver.bundle_path.parent.glob(".*.tmp"))  # no temporary left


ZEROS = b'"' + b"0" * 64 + b'"'


@pytest.mark.parametrize(
    "make, reason",
    [
        (lambda: (b'{"op": "push", "size": 5}\n', b"hello"), "unauthenticated: no mac"),
        (lambda: (b'{"op": "push", "size": 5, "mac": "00"}\n', b"hello"), "$.mac: must be 64 lowercase hex digits"),
        (lambda: (b'{"op": "push", "size": 5, "sha256": ' + ZEROS + b', "mac": ' + ZEROS + b"}\n", b"hello"),
         "unauthenticated: wrong mac"),  # fmt: skip
        (lambda: (b'{"op": "push", "size": 5, "mac": ' + ZEROS + b"}\n", b"hello"), "$.sha256: must be"),
        (lambda: (b"not json\n", b""), "the header: not JSON"),
        (lambda: (b'{"op": "format_disk"}\n', b""), "$.op: must be 'push' or 'telemetry'"),
        (lambda: (b'{"op": "push", "size": 99999999, "mac": "x"}\n', b""), "over the limit"),
        (lambda: (b'{"op": "push", "size": -1, "mac": "x"}\n', b""), "$.size: must be a non-negative integer"),
        (lambda: (b"{" + b" " * 5000 + b"\n", b""), "header line over 4096"),
    ],
)
def test_bad_requests_are_refused_and_nothing_is_replaced(receiver, make, reason):
    header, body = make()
    reply = _raw(receiver, header, body)
    assert reply == {"ok": False, "error": reply["error"]} and reason in reply["error"]
    assert receiver.bundle_path.read_bytes() == OLD and receiver.accepted == 0


def test_a_wrong_token_or_a_tampered_or_truncated_bundle_is_refused(receiver):
    with pytest.raises(bridge.BridgeError, match="wrong mac"):
        bridge.push_bundle("127.0.0.1", receiver.port, "an attacker's token!", GOOD)
    tampered = GOOD.replace(b"7694.0", b"9694.0")  # valid JSON, right MAC, wrong content hash
    with pytest.raises(bridge.BridgeError, match="invalid bundle: hash does not match"):
        bridge.push_bundle("127.0.0.1", receiver.port, TOKEN, tampered)
    with pytest.raises(bridge.BridgeError, match="invalid bundle: not JSON"):
        bridge.push_bundle("127.0.0.1", receiver.port, TOKEN, GOOD[:-40])
    with socket.create_connection(("127.0.0.1", receiver.port), timeout=3.0) as s:  # authenticated, then cut
        nonce = json.loads(s.makefile("rb").readline())["nonce"]
        whole = b"x" * 100
        head = {"op": "push", "size": 100, "sha256": hashlib.sha256(whole).hexdigest()}
        head["mac"] = bridge.mac_for(TOKEN, "push", nonce, whole)
        s.sendall(json.dumps(head).encode() + b"\n" + whole[:5])
        s.shutdown(socket.SHUT_WR)
        reply = json.loads(s.makefile("rb").readline())
    assert "ended after 5 of 100 bytes" in reply["error"]
    assert receiver.bundle_path.read_bytes() == OLD
    with pytest.raises(bridge.BridgeError, match="at least 16"):
        bridge.push_bundle("127.0.0.1", receiver.port, "short", GOOD)


def test_telemetry_streams_to_an_authenticated_subscriber(receiver):
    out = io.StringIO()
    t = threading.Thread(target=lambda: bridge.stream_telemetry("127.0.0.1", receiver.port, TOKEN, out, 1.0))
    t.start()
    for _ in range(100):
        if receiver.subscribers:
            break
        threading.Event().wait(0.01)
    for k in range(5):
        receiver.write(json.dumps({"t": k * 0.005}) + "\n")
    t.join()
    assert [json.loads(x)["t"] for x in out.getvalue().splitlines()] == [0.0, 0.005, 0.01, 0.015, 0.02]
    with pytest.raises(bridge.BridgeError, match="wrong mac"):
        bridge.stream_telemetry("127.0.0.1", receiver.port, "not the token, sorry", io.StringIO(), 0.1)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(header=st.binary(max_size=200), body=st.binary(max_size=300))
def test_bridge_fuzzing_never_crashes_and_never_accepts(receiver, header, body):
    reply = _raw(receiver, header.replace(b"\n", b" ") + b"\n", body, close_early=True)
    assert reply.get("ok") is False
    assert receiver.bundle_path.read_bytes() == OLD and receiver.accepted == 0
