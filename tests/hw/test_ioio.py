import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hw import ioio


def test_golden_host_messages():
    # from the protocol definition (hw/ioio.py's table), written out by hand
    assert ioio.hard_reset() == b"\x00IOIO"
    assert ioio.soft_reset() == b"\x01"
    assert ioio.check_interface(b"IOIO0003") == b"\x02IOIO0003"
    assert ioio.set_pin_digital_out(10, False) == bytes([0x03, 0x28])  # 10 << 2
    assert ioio.set_pin_digital_out(5, True, open_drain=True) == bytes([0x03, 0x17])  # 5 << 2 | 2 | 1
    assert ioio.set_digital_out_level(11, True) == bytes([0x04, 0x2D])
    assert ioio.set_pin_digital_in(36, "up") == bytes([0x05, 0x91])
    assert ioio.set_change_notify(37, True) == bytes([0x06, 0x95])
    assert ioio.set_pin_pwm(12, 0) == bytes([0x08, 0x0C, 0x80])
    assert ioio.set_pwm_duty_cycle(1, 0x1234, 2) == bytes([0x09, 0x06, 0x34, 0x12])
    assert ioio.set_pwm_period(0, 15999, 1) == bytes([0x0A, 0x00, 0x7F, 0x3E])
    assert ioio.set_pwm_period(2, 1000, 256) == bytes([0x0A, 0x05, 0xE8, 0x03])  # 256x -> 1
    assert ioio.set_pwm_period(1, 10, 64) == bytes([0x0A, 0x82, 0x0A, 0x00])  # 64x -> 2


def test_motor_commands_to_pins():
    period, scale = ioio.pwm_period_for(1000.0)
    assert (period, scale) == (15999, 1)
    fwd = ioio.motor_command("left", 500, period)
    assert fwd == ioio.set_digital_out_level(10, True) + ioio.set_digital_out_level(
        11, False
    ) + ioio.set_pwm_duty_cycle(0, 8000)
    back = ioio.motor_command("right", -2000, period)  # clipped to full reverse
    assert back == ioio.set_digital_out_level(5, False) + ioio.set_digital_out_level(6, True) + ioio.set_pwm_duty_cycle(
        1, 15999
    )
    assert ioio.motor_command("left", 0, period).endswith(ioio.set_pwm_duty_cycle(0, 0))
    with pytest.raises(ioio.ProtocolError, match="finite"):
        ioio.motor_command("left", float("nan"), period)
    assert len(ioio.motor_setup()) > 0


def test_decoder_handles_partial_and_bad_streams():
    d = ioio.Decoder()
    msg = b"\x00IOIO" + b"HWID0001" + b"BOOT0002" + b"FW000003" + b"\x04\x59" + b"\x02\x01"
    assert d.feed(msg[:10]) == []
    out = d.feed(msg[10:])
    assert out == [
        ("established", b"HWID0001", b"BOOT0002", b"FW000003"),
        ("digital_in", 22, True),
        ("interface", True),
    ]
    with pytest.raises(ioio.ProtocolError, match="unexpected opcode 0x7f"):
        ioio.Decoder().feed(b"\x7f")
    with pytest.raises(ioio.ProtocolError, match="magic"):
        ioio.Decoder().feed(b"\x00IOXO" + bytes(24))


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=64))
def test_decoder_never_crashes_on_noise(data):
    try:
        ioio.Decoder().feed(data)
    except ioio.ProtocolError:
        pass


def test_quadrature_counts_direction_missed_edges_and_speed():
    q = ioio.Quadrature(counts_per_rev=4)
    seq = [(0, 0), (0, 1), (1, 1), (1, 0), (0, 0)]  # one full cycle forward: 4 counts
    q.sample(0.0)
    for a, b in seq:
        q.update(a, b)
    assert q.count == 4 and q.angle_rad == pytest.approx(2 * math.pi)
    assert q.sample(0.5) == pytest.approx(2 * math.pi / 0.5)  # one turn in 0.5 s
    assert q.sample(0.501) == pytest.approx(2 * math.pi / 0.5)  # window under 4 ms: kept
    q.update(1, 1)  # both channels changed at once: a missed edge
    assert q.errors == 1 and q.count == 4
    for a, b in reversed(seq[:-1]):
        q.update(a, b)
    assert q.count < 4  # backward
    assert q.sample(1.0) < 0
    assert ioio.Quadrature(4).sample(0.0) == 0.0  # no window yet


def test_golden_board_messages_and_host_decoding():
    assert ioio.soft_close() == b"\x1d"
    assert ioio.report_digital_in(36, True) == bytes([0x04, 0x91])
    assert ioio.check_interface_response(True) == b"\x02\x01"
    est = ioio.establish_connection(b"SPRK0016", b"IOIO0400", b"IOIO0506")
    assert est == b"\x00IOIOSPRK0016IOIO0400IOIO0506"
    assert ioio.Decoder().feed(est + b"\x1d")[-1] == ("soft_close",)
    host = ioio.HostDecoder()
    stream = (
        ioio.hard_reset()
        + ioio.check_interface(b"IOIO0003")
        + ioio.set_pin_digital_out(10, True, open_drain=True)
        + ioio.set_digital_out_level(11, True)
        + ioio.set_pin_digital_in(36, "down")
        + ioio.set_change_notify(37, True)
        + ioio.set_pin_pwm(12, 0)
        + ioio.set_pwm_period(2, 1000, 256)
        + ioio.set_pwm_duty_cycle(1, 0x1234, 2)
        + ioio.soft_reset()
        + ioio.soft_close()
    )
    assert host.feed(stream[:7]) == [("hard_reset",)]
    assert host.feed(stream[7:]) == [
        ("check_interface", b"IOIO0003"),
        ("digital_out", 10, True, True),
        ("digital_out_level", 11, True),
        ("digital_in", 36, "down"),
        ("change_notify", 37, True),
        ("pin_pwm", 12, 0, True),
        ("pwm_period", 2, 1000, 256),
        ("pwm_duty", 1, 0x1234, 2),
        ("soft_reset",),
        ("soft_close",),
    ]
    for period, scale in ((15999, 1), (10, 8), (10, 64), (7, 256)):
        assert ioio.HostDecoder().feed(ioio.set_pwm_period(3, period, scale)) == [("pwm_period", 3, period, scale)]
    with pytest.raises(ioio.ProtocolError, match="unexpected opcode 0x07 from the host"):
        ioio.HostDecoder().feed(b"\x07")
    with pytest.raises(ioio.ProtocolError, match="PWM module"):
        ioio.HostDecoder().feed(bytes([0x09, 0x3C, 0, 0]))  # PWM module 15
    with pytest.raises(ioio.ProtocolError, match="pin must be"):
        ioio.HostDecoder().feed(bytes([0x04, 0xFC]))  # pin 63


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=64))
def test_host_decoder_never_crashes_on_noise(data):
    try:
        ioio.HostDecoder().feed(data)
    except ioio.ProtocolError:
        pass
