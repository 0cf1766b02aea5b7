from benchmarks.qr_range import agreement, decodes


def test_geometry_qr_reader_agrees_with_the_decoder_on_random_views():
    """The fitted envelope agrees with cv2.QRCodeDetector on 93.8 % of 400 held-out views
    (docs/arena.md); on 80 others it must agree on at least 85 %, with both outcomes
    present."""
    frac, n, decoded = agreement(80, seed=5)
    assert n == 80 and 15 <= decoded <= 65
    assert frac >= 0.85


def test_the_range_table_reads_near_and_facing_codes_only():
    """The calibration's two robots: a genome-sized code is read at 0.3 m facing the
    receiver, by OpenCV and by the envelope, and neither reads it at 0.6 m or at 75°."""
    for reader in ("decode", "geometry"):
        assert decodes(0.3, 0.0, reader=reader)
        assert not decodes(0.6, 0.0, reader=reader) and not decodes(0.3, 75.0, reader=reader)
