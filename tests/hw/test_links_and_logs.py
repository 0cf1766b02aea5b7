import json
import math
import os
import socket

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from arena.scenario import FROZEN_BALANCE
from behaviours.bundle import BundleError, bundle_dict
from hw.phone import PhoneConfig
from hw.runtime import Safety
from hw.telemetry import LogError, read_log
from hw.transport import LinkLost, SerialLink, TcpLink


def test_tcp_link_carries_bytes_and_reports_a_closed_peer():
    server = socket.create_server(("127.0.0.1", 0))
    a = TcpLink.connect("127.0.0.1", server.getsockname()[1])
    b = TcpLink(server.accept()[0])
    a.send(b"\x00IOIO" * 1000)
    got = b""
    while len(got) < 5000:
        got += b.receive(1.0)
    assert got == b"\x00IOIO" * 1000 and a.bytes_sent == 5000 and b.bytes_received == 5000
    assert b.receive(0.0) == b""  # nothing more, no wait
    a.close()
    with pytest.raises(LinkLost, match="closed"):
        b.receive(1.0)
    with pytest.raises(LinkLost):
        b.send(b"x")
    with pytest.raises(LinkLost, match="cannot connect"):
        TcpLink.connect("127.0.0.1", server.getsockname()[1] + 1 if server.getsockname()[1] < 65535 else 1, 0.5)
    server.close()


def test_serial_link_over_a_pseudo_terminal():
    master, slave = os.openpty()
    link = SerialLink(slave, baud=115200)
    os.write(master, b"\x04\x91\x1d")
    assert link.receive(1.0) == b"\x04\x91\x1d"
    link.send(b"\x01")
    assert os.read(master, 10) == b"\x01"
    os.close(master)
    with pytest.raises(LinkLost):
        link.receive(1.0)
    with pytest.raises(ValueError, match="baud"):
        SerialLink(os.openpty()[1], baud=12345)


def _line(**kw):
    rec = {"t": 0.0, "stamp": 0.0, "theta": 0.0, "theta_dot": 0.0, "phi_dot_L": 0.0, "phi_dot_R": 0.0}
    rec.update({"u_L": 0.0, "u_R": 0.0, "stopped": ""}, **kw)
    return json.dumps(rec)


def test_read_log_accepts_good_records_and_names_the_bad_line(tmp_path):
    good = [_line(t=0.005 * k) for k in range(3)]
    assert len(read_log(good)) == 3
    cases = [
        (good + ['{"t": 1.0, "theta": NaN}'], r"4: \$.theta: non-finite number NaN"),
        (good + ["[1, 2]"], "4: a record must be a JSON object"),
        (good + ["{oops"], "4: not JSON"),
        (good + ['{"t": 1.0, "theta": 0.1}'], r"4: \$.theta_dot: must be a finite number, got None"),
        (good + [_line(t=0.0)], r"4: \$.t: times must increase"),
        (good + [_line(t=1.0, stopped=3)], r"4: \$.stopped: must be a string"),
        (good + [_line(t=1.0, u_L=1e400)], r"4: \$.u_L: non-finite number Infinity"),  # json writes inf so
        ([], "no records"),
    ]
    for lines, msg in cases:
        with pytest.raises(LogError, match=msg):
            read_log(lines)
    big = tmp_path / "big.ndjson"
    big.write_text("\n".join(good) + "\n")
    with pytest.raises(LogError, match="over the limit"):
        read_log(big, max_bytes=100)
    (tmp_path / "bin.ndjson").write_bytes(b"\xff\xfe")
    with pytest.raises(LogError, match="not UTF-8"):
        read_log(tmp_path / "bin.ndjson")
    with pytest.raises(LogError, match="cannot read"):
        read_log(tmp_path / "missing.ndjson")


HUGE = 10**400
GOOD_LINES = [_line(t=0.005 * k) for k in range(3)]
#: name -> (line 4 of a log after three good ones, what the error must say)
HOSTILE_LOGS = {
    "theta 10**400": (_line(t=1.0, theta=HUGE), "telemetry:4: $.theta: integer of 401 digits is beyond"),
    "t 10**400": (_line(t=HUGE), "telemetry:4: $.t: integer of 401 digits"),
    "stamp 10**400": (_line(t=1.0, stamp=HUGE), "telemetry:4: $.stamp: integer of 401 digits"),
    "u_L -10**400": (_line(t=1.0, u_L=-HUGE), "telemetry:4: $.u_L: integer of 402 digits"),
    "theta 1e400": (_line(t=1.0, theta=0.5).replace("0.5", "1e400"), "telemetry:4: $.theta: non-finite number inf"),
    "theta NaN": (_line(t=1.0, theta=0.5).replace("0.5", "NaN"), "telemetry:4: $.theta: non-finite number NaN"),
    "theta repeated": (_line(t=1.0)[:-1] + ', "theta": 99.0}', "telemetry:4: repeats the key 'theta'"),
    "theta nested 30 deep": (_line(t=1.0, theta=0.5).replace("0.5", "[" * 30 + "0.5" + "]" * 30), "telemetry:4: "),
    "theta true": (_line(t=1.0, theta=True), "telemetry:4: $.theta: must be a finite number, got True"),
    "line nested 100000 deep": ('{"t": ' + "[" * 100_000 + "]" * 100_000 + "}", "telemetry:4: "),
}


@pytest.mark.parametrize("name", list(HOSTILE_LOGS))
def test_hostile_log_lines_are_refused_naming_the_line_and_field(tmp_path, name):
    line, message = HOSTILE_LOGS[name]
    with pytest.raises(LogError) as err:
        read_log(GOOD_LINES + [line])
    assert str(err.value).startswith(message) and "\n" not in str(err.value)
    f = tmp_path / "hostile.ndjson"
    f.write_text("\n".join(GOOD_LINES + [line]) + "\n")
    with pytest.raises(LogError, match="hostile.ndjson:4: "):
        read_log(f)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.text(max_size=80), max_size=5))
def test_read_log_never_crashes_on_noise(lines):
    try:
        read_log(lines)
    except LogError:
        pass


def test_bundle_calibration_is_validated_and_used():
    b = bundle_dict(
        [("balance", list(FROZEN_BALANCE), {})],
        calibration={"motor": {"counts_per_rev": 1000, "encoder_sign_R": -1}, "thresholds": {"stale_s": 0.01}},
    )
    cfg = PhoneConfig.from_bundle(b)
    assert cfg.counts_per_rev == 1000 and cfg.encoder_signs == (1, -1) and cfg.watchdog_s == 0.015
    sf = Safety.from_bundle(b)
    assert sf.stale_s == 0.01 and sf.max_slew == 200.0 and sf.fall_cutoff_rad == pytest.approx(math.radians(80))
    bad = [
        ({"wheels": {}}, "calibration.wheels: unknown"),
        ({"motor": {"gear": 3}}, "calibration.motor.gear: unknown"),
        ({"motor": {"counts_per_rev": 1.5}}, "calibration.motor.counts_per_rev: must be an integer"),
        ({"motor": {"encoder_sign_L": 0}}, "must be -1 or 1"),
        ({"thresholds": {"stale_s": 5.0}}, r"calibration.thresholds.stale_s: must be a number in \[0.001, 0.5\]"),
        ({"imu": {"tilt_offset_rad": float("nan")}}, r"\$.calibration.imu.tilt_offset_rad: non-finite number nan"),
        ({"camera": {"width_px": True}}, r"width_px: must be a number in \[16, 4096\], got True"),
        ({"camera": {"width_px": 160.5}}, "width_px: must be an integer"),
    ]
    for cal, msg in bad:
        with pytest.raises(BundleError, match=msg):
            bundle_dict([("balance", list(FROZEN_BALANCE), {})], calibration=cal)
