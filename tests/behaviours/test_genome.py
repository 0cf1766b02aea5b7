import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from behaviours.genome import MAX_PAYLOAD_CHARS, Genome, GenomeError, decode, encode

THETA = (290.0, 955.0, 4.0, 226.0, 1096.0, 9.0, 204.0, 189.0, 1092.0, 48.0, -2230.0, -33.0, -11.0, 25.0)


def test_round_trip_and_checksum():
    g = Genome("robot_3", "approach", THETA)
    text = encode(g)
    assert decode(text) == g and len(text) < 400
    data = json.loads(text)
    data["theta"][0] = 291.0  # one gene changed in transit
    with pytest.raises(GenomeError, match="checksum does not match"):
        decode(json.dumps(data))


@pytest.mark.parametrize(
    "payload, message",
    [
        ("x" * (MAX_PAYLOAD_CHARS + 1), "more than"),
        ("{not json", "not JSON"),
        ("[1, 2]", "exactly the keys"),
        ('{"v": 1, "id": "a", "layer": "b", "theta": [NaN], "crc": 0}', "non-finite number NaN"),
        ('{"v": 1, "id": "a", "layer": "b", "theta": [1e400], "crc": 0}', "finite"),
        ('{"v": 1, "id": "a", "layer": "b", "theta": ["1"], "crc": 0}', r"theta\[0\] must be a number"),
        ('{"v": 2, "id": "a", "layer": "b", "theta": [1], "crc": 0}', "unknown payload version"),
        ('{"v": 1, "id": "a; rm -rf", "layer": "b", "theta": [1], "crc": 0}', "id must be"),
        ('{"v": 1, "id": "a", "layer": "b", "theta": [1], "crc": 0, "extra": 1}', "exactly the keys"),
        ('{"v": 1, "id": "a", "layer": "b", "theta": [], "crc": 0}', "1 to 64 numbers"),
        (b"bytes", "must be text"),
    ],
)
def test_bad_payloads_are_rejected_with_a_reason(payload, message):
    with pytest.raises(GenomeError, match=message):
        decode(payload)


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=300))
def test_arbitrary_text_never_crashes(text):
    try:
        decode(text)
    except GenomeError:
        pass


# ---------------------------------------------------------------- hostile payloads
import zlib  # noqa: E402


def _crc(v, id_, layer, theta) -> int:
    body = {"v": v, "id": id_, "layer": layer, "theta": theta}
    return zlib.crc32(json.dumps(body, sort_keys=True, separators=(",", ":")).encode())


def _payload(theta_text: str, crc: int = 0, v: str = "1") -> str:
    return '{"v": ' + v + ', "id": "a", "layer": "b", "theta": ' + theta_text + ', "crc": ' + str(crc) + "}"


def _repeated(key: str) -> str:
    """A payload naming ``key`` twice; the checksum fits the second (last-wins) value."""
    good = {"v": 1, "id": "robot_3", "layer": "approach", "theta": [1.0, 2.0]}
    crc = _crc(**{"v": 1, "id_": "robot_3", "layer": "approach", "theta": [1.0, 2.0]})
    first = {"id": '"evil"', "theta": "[-1.0, -2.0]", "crc": "0", "v": "1"}[key]
    body = ", ".join(f'"{k}": {json.dumps(v)}' for k, v in {**good, "crc": crc}.items())
    return "{" + f'"{key}": {first}, ' + body + "}"


HUGE = 10**400
#: name -> (payload, what the error must say); each is refused with a GenomeError
HOSTILE = {
    "theta 1e400": (_payload("[1e400]"), "$.theta[0]: non-finite number inf"),
    "theta -1e400": (_payload("[2.0, -1e400]"), "$.theta[1]: non-finite number -inf"),
    "theta NaN": (_payload("[NaN]"), "$.theta[0]: non-finite number NaN"),
    "theta Infinity": (_payload("[Infinity]"), "$.theta[0]: non-finite number Infinity"),
    "theta 10**400": (_payload(f"[{HUGE}]", _crc(1, "a", "b", [HUGE])), "$.theta[0]: integer of 401 digits is beyond"),
    "theta -10**400": (_payload(f"[-{HUGE}]"), "$.theta[0]: integer of 402 digits is beyond"),
    "theta 2**53 + 1": (_payload(f"[{2**53 + 1}]"), "$.theta[0]: integer"),
    "crc 10**400": (_payload("[1.0]", HUGE), "$.crc: integer of 401 digits"),
    "v 10**400": (_payload("[1.0]", v=str(HUGE)), "$.v: integer of 401 digits"),
    "theta nested 500 deep": (_payload("[" * 500 + "1" + "]" * 500), "nested 501 deep, more than the limit of 2"),
    "payload nested 590 deep": ("[" * 590 + "]" * 590, "nested 590 deep, more than the limit of 2"),
    "id repeated": (_repeated("id"), "repeats the key 'id'"),
    "theta repeated": (_repeated("theta"), "repeats the key 'theta'"),
    "crc repeated": (_repeated("crc"), "repeats the key 'crc'"),
    "v true": (_payload("[1.0]", v="true"), "unknown payload version True"),
}


@pytest.mark.parametrize("name", list(HOSTILE))
def test_hostile_payloads_are_refused_naming_the_field(name):
    payload, message = HOSTILE[name]
    assert len(payload) <= MAX_PAYLOAD_CHARS  # what a QR code can carry
    with pytest.raises(GenomeError) as err:
        decode(payload)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_the_repeated_key_payloads_would_pass_a_last_wins_parser():
    """What makes them hostile: with the first value dropped each is a valid genome."""
    for key in ("id", "theta", "crc"):
        data = json.loads(_repeated(key))  # the standard parser keeps the last value
        assert decode(json.dumps(data)).id == "robot_3"


def test_a_genome_built_in_code_refuses_a_huge_integer_too():
    with pytest.raises(GenomeError, match=r"theta\[1\] must be finite and at most 1e\+09 in size"):
        Genome("a", "b", (1.0, HUGE))
