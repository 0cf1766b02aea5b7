import math
import re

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


def test_golden_analog_messages_both_ways():
    # host -> board: open pin 31 as an analog input, sample it (enable << 7 | pin)
    assert ioio.set_pin_analog_in(31) == bytes([0x0B, 31])
    assert ioio.set_analog_in_sampling(33, True) == bytes([0x0C, 0x80 | 33])
    assert ioio.set_analog_in_sampling(46, False) == bytes([0x0C, 46])
    assert ioio.ranger_setup() == bytes([0x0B, 31, 0x0C, 0x9F, 0x0B, 32, 0x0C, 0xA0, 0x0B, 33, 0x0C, 0xA1])
    assert ioio.HostDecoder().feed(ioio.ranger_setup()[:4] + ioio.set_analog_in_sampling(31, False)) == [
        ("pin_analog_in", 31),
        ("analog_sampling", 31, True),
        ("analog_sampling", 31, False),
    ]
    # board -> host: the format, then samples 1, 1023, 517, 0, 600: a header per 4 pins
    # with their 2 low bits (1 | 3 << 2 | 1 << 4 | 0 << 6 = 0x1D), then the 8 high bits
    pins = (31, 32, 33, 40, 41)
    assert ioio.report_analog_in_format(pins) == bytes([0x0C, 5, 31, 32, 33, 40, 41])
    status = ioio.report_analog_in_status((1, 1023, 517, 0, 600))
    assert status == bytes([0x0B, 0x1D, 0, 255, 129, 0, 600 & 3, 600 >> 2])
    d = ioio.Decoder()
    stream = ioio.report_analog_in_format(pins) + status
    out = [m for k in range(len(stream)) for m in d.feed(stream[k : k + 1])]  # byte by byte
    assert out[0] == ("analog_format", pins)
    kind, values = out[1]
    assert kind == "analog_in" and [p for p, _ in values] == list(pins)
    assert [v for _, v in values] == pytest.approx([s / 1023 * 3.3 for s in (1, 1023, 517, 0, 600)], abs=1e-15)
    assert ioio.analog_code(3.3) == 1023 and ioio.analog_code(-1.0) == 0 and ioio.analog_code(9.0) == 1023
    assert ioio.analog_code(1.0) == round(1023 / 3.3)
    assert d.feed(ioio.soft_reset()) == [("soft_reset",)] and d.analog_pins == ()  # the format is forgotten


@pytest.mark.parametrize(
    "stream, message",
    [
        (bytes([0x0B, 0x00, 0x10]), "analog status before any analog format"),
        (bytes([0x0C, 17]), "17 pins, the board has 16 analog inputs"),
        (bytes([0x0C, 255]), "255 pins"),
        (bytes([0x0C, 2, 31, 12]), "pin 12 is not an analog input"),
        (bytes([0x0C, 2, 31, 31]), "a pin is listed twice"),
        (bytes([0x0C, 0, 0x0B]), "analog status before any analog format (or of no pins)"),
    ],
)
def test_bad_analog_reports_are_protocol_errors_naming_the_field(stream, message):
    with pytest.raises(ioio.ProtocolError, match=re.escape(message)):
        ioio.Decoder().feed(stream)


def test_bad_analog_arguments_are_refused_naming_them():
    with pytest.raises(ioio.ProtocolError, match="pin 12 is not an analog input"):
        ioio.set_pin_analog_in(12)
    with pytest.raises(ioio.ProtocolError, match="pin must be"):
        ioio.set_analog_in_sampling(48, True)
    with pytest.raises(ioio.ProtocolError, match="pin 5 is not an analog input"):
        ioio.HostDecoder().feed(bytes([0x0B, 5]))
    with pytest.raises(ioio.ProtocolError, match="pin 30 is not an analog input"):
        ioio.HostDecoder().feed(bytes([0x0C, 0x80 | 30]))
    with pytest.raises(ioio.ProtocolError, match="analog sample must be an integer in"):
        ioio.report_analog_in_status((1024,))
    with pytest.raises(ioio.ProtocolError, match="at most 16 distinct pins"):
        ioio.report_analog_in_format((31, 31))
    with pytest.raises(ioio.ProtocolError, match="finite"):
        ioio.analog_code(float("nan"))


#: a format of the rangers' pins, so that noise after it reaches the status messages
RANGER_FORMAT = ioio.report_analog_in_format(ioio.PINS["rangers"])


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=96), st.lists(st.integers(1, 8), max_size=24))
def test_the_decoder_with_an_analog_format_never_crashes_and_chunks_change_nothing(data, cuts):
    """Noise after a valid format, fed at once and in chunks: only ProtocolError, the same
    messages either way (a partial message is kept, never guessed at)."""

    def run(chunks):
        d, out = ioio.Decoder(), []
        try:
            for c in chunks:
                out += d.feed(c)
        except ioio.ProtocolError as exc:
            return out, str(exc)
        return out, None

    stream = RANGER_FORMAT + data
    whole = run([stream])
    chunks, k = [], 0
    for n in cuts:
        chunks.append(stream[k : k + n])
        k += n
    chunks.append(stream[k:])
    pieces = run(chunks)
    assert pieces[1] == whole[1]  # the same error, or none
    if whole[1] is None:
        assert pieces[0] == whole[0]
    else:  # a feed that raises returns nothing of its call; the chunks before it had theirs
        assert whole[0] == pieces[0][: len(whole[0])]


def test_a_long_hostile_stream_ends_in_a_protocol_error_quickly():
    import time

    rng = __import__("random").Random(5)
    data = RANGER_FORMAT + bytes(rng.randrange(256) for _ in range(200_000))
    t0 = time.perf_counter()
    with pytest.raises(ioio.ProtocolError):
        d = ioio.Decoder()
        for k in range(0, len(data), 4096):
            d.feed(data[k : k + 4096])
    assert time.perf_counter() - t0 < 1.0
    # a valid stream of 10 000 statuses decodes in one feed
    many = RANGER_FORMAT + ioio.report_analog_in_status((100, 200, 300)) * 10_000
    assert len(ioio.Decoder().feed(many)) == 10_001
