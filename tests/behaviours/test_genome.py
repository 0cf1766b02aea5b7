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
