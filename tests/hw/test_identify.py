import json

import numpy as np
import pytest

from arena.scenario import FROZEN_BALANCE
from behaviours.bundle import bundle_dict, read_bundle, write_bundle
from hw import hil
from hw.identify import identify_log, model_ab, relative_error, retune
from hw.telemetry import read_log

BALANCE = bundle_dict([("balance", list(FROZEN_BALANCE), {})])


@pytest.fixture(scope="module")
def hil_log(tmp_path_factory):
    """60 s of HIL telemetry, balancing with random command steps (+-600, 50 ms)."""
    path = tmp_path_factory.mktemp("identify") / "telemetry.ndjson"
    with open(path, "w", encoding="utf-8") as fh:
        r = hil.run_hil(BALANCE, seconds=60.0, seed=0, start="upright", excite=600.0, telemetry_stream=fh)
    assert r.phone_fault == "" and r.max_tilt_after_stand_deg < 10.0
    return path


@pytest.fixture(scope="module")
def fit(hil_log):
    return identify_log(read_log(hil_log))


def test_identify_recovers_the_simulated_robots_A_B_within_5_percent(hil_log, fit):
    records = read_log(hil_log)
    A0, B0 = model_ab()
    assert fit["converged"] and fit["transitions"] > 10_000
    assert relative_error(fit["A"], A0) <= 0.05 and relative_error(fit["B"], B0) <= 0.05
    # the IMU's biases (hil.ImuNoise: 3 mrad, 10 mrad/s) come out of the same fit
    assert fit["imu_bias"] == pytest.approx((0.003, 0.01), rel=0.15)
    # the thesis's eq. 2.3 on the same log is far off (encoder averaging, IMU age)
    plain = identify_log(records, method="eq2.3")
    assert relative_error(plain["A"], A0) > 5 * relative_error(fit["A"], A0)


def test_retune_writes_dlqr_gains_that_balance_the_hil_robot(fit, tmp_path):
    A0, B0 = model_ab()
    new, K = retune(BALANCE, fit["A"], fit["B"])
    _, K0 = retune(BALANCE, A0, B0)
    assert np.allclose(K, K0, rtol=0.1)
    assert new["layers"][0]["params"][:3] == pytest.approx([-K[0, 0], -K[0, 1], -(K[0, 2] + K[0, 3])])
    assert new["layers"][0]["params"][3:] == list(FROZEN_BALANCE[3:])  # the CPG is kept
    write_bundle(tmp_path / "new.json", new)
    r = hil.run_hil(read_bundle(tmp_path / "new.json"), seconds=10.0, seed=1, start="upright")
    assert r.success and r.max_tilt_after_stand_deg < 5.0


def test_identify_command_writes_the_retuned_bundle(hil_log, tmp_path, capsys):
    from scenarios.cli import main

    write_bundle(tmp_path / "b.json", BALANCE)
    out = tmp_path / "retuned.json"
    assert main(["identify", str(hil_log), "--bundle", str(tmp_path / "b.json"), "--out", str(out)]) == 0
    assert "K = [" in capsys.readouterr().out
    assert read_bundle(out)["source"]["method"] == "sampled"
    bad = tmp_path / "bad.ndjson"
    bad.write_text(json.dumps({"t": 0.0}) + "\n")
    assert main(["identify", str(bad), "--bundle", str(tmp_path / "b.json")]) == 2
    assert "bad.ndjson:1: $.theta: must be a finite number, got None" in capsys.readouterr().err


def test_a_log_without_excitation_is_refused_clearly():
    r = hil.run_hil(BALANCE, seconds=3.0, seed=0, start="upright", keep_telemetry=True)
    with pytest.raises(ValueError, match="usable ticks|excite"):
        identify_log(r.telemetry[:400])


@pytest.mark.parametrize(
    "q, r, message",
    [
        ((1.0, 0.1, 0.05, float("nan")), 1e-5, "Q must be 4 finite weights"),
        ((1.0, 0.1, 0.05, -1.0), 1e-5, "Q must be 4 finite weights"),
        ((1.0, 0.1, 0.05), 1e-5, "Q must be 4 finite weights"),
        ((1.0, 0.1, 0.05, 10**400), 1e-5, "Q must be 4 weights and R one"),
        ((1.0, 0.1, 0.05, 0.05), float("nan"), "R must be a finite weight > 0"),
        ((1.0, 0.1, 0.05, 0.05), 0.0, "R must be a finite weight > 0"),
        ((1.0, 0.1, 0.05, 0.05), float("inf"), "R must be a finite weight > 0"),
        ((1.0, 0.1, 0.05, 0.05), True, "R must be a finite weight > 0"),
    ],
)
def test_retune_refuses_bad_weights(q, r, message):
    A0, B0 = model_ab()
    with pytest.raises(ValueError, match=message):
        retune(BALANCE, A0, B0, q, r)
    bad = A0.copy()
    bad[0, 0] = float("nan")
    with pytest.raises(ValueError, match="finite 4x4"):
        retune(BALANCE, bad, B0)
