import pytest

from arena.sensors.observer import qr_reader


def test_the_observer_reads_qr_the_way_its_vision_matches():
    assert qr_reader(True, "camera") == "decode" and qr_reader(True, "analytic") == "geometry"
    assert qr_reader("decode", "analytic") == "decode" and qr_reader(False, "camera") is None
    with pytest.raises(ValueError, match="read_qr"):
        qr_reader("yes", "analytic")
