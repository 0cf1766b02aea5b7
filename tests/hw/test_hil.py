import math
from pathlib import Path

import pytest

from arena.scenario import FROZEN_BALANCE
from behaviours.bundle import bundle_dict, read_bundle
from hw import hil

BALANCE = bundle_dict([("balance", list(FROZEN_BALANCE), {})])


#: the best run of ``phonebots run standup`` (seed 0): "EPHE-AB-mean, sigma0 from LQR",
#: run 4, learned by the thesis's criterion (tests/data/README.md)
LEARNED = Path(__file__).parent.parent / "data" / "standup_learned.json"


def test_hil_stands_the_robot_up_with_the_learned_bundle_and_balances_60_s():
    bundle = read_bundle(LEARNED)
    assert bundle["source"]["scenario"] == "standup" and bundle["source"]["success"]
    r = hil.run_hil(bundle, seconds=60.0, seed=0)
    assert r.success, r.summary()
    assert r.stood_up_at_s < 5.0
    assert r.balanced_s == pytest.approx(60.0, abs=0.01)
    assert r.max_tilt_after_stand_deg < 5.0 and r.last10_within_5deg
    assert r.phone_fault == "" and r.ticks > 12_000
    assert r.board_closed == "soft close"  # the phone closed the link at the end


@pytest.mark.parametrize(
    "kind, phone_fault, board_closed",
    [
        ("stall", "", "soft close"),
        ("drop_link", "link lost", "link lost"),
        ("corrupt", "corrupt packet: unexpected opcode 0x7f from the board", "soft close"),
        ("stale_imu", "", "soft close"),
    ],
)
def test_each_fault_turns_the_motors_off_within_20_ms(kind, phone_fault, board_closed):
    for seed, t_fault in ((0, 1.0), (1, 1.0013), (2, 1.0031)):
        r = hil.run_hil(BALANCE, seconds=2.0, seed=seed, start="upright", faults=[{"kind": kind, "t_s": t_fault}])
        (f,) = r.faults
        assert f["motors_off_after_s"] is not None and f["motors_off_after_s"] <= 0.020, (kind, seed, f)
        assert r.phone_fault.startswith(phone_fault) and r.board_closed.startswith(board_closed)


def test_a_stalled_loop_resumes_after_the_watchdog_stop():
    r = hil.run_hil(
        BALANCE, seconds=3.0, seed=0, start="upright", faults=[{"kind": "stall", "t_s": 1.0, "duration_s": 0.05}]
    )
    assert r.faults[0]["motors_off_after_s"] <= 0.020
    assert r.phone_fault == "" and r.max_tilt_after_stand_deg < 10.0  # it caught itself again


def test_bad_fault_specs_are_refused():
    with pytest.raises(ValueError, match="kind in"):
        hil.run_hil(BALANCE, seconds=1.0, faults=[{"kind": "meteor", "t_s": 1.0}])
    with pytest.raises(ValueError, match="t_s must be a finite time"):
        hil.run_hil(BALANCE, seconds=1.0, faults=[{"kind": "stall", "t_s": math.nan}])


def test_the_board_simulator_encodes_encoder_edges_in_gray_order():
    import numpy as np

    robot = hil.SimRobot(np.random.default_rng(0), start="upright")
    robot.commands = np.array([800.0, -800.0])  # spin in place: left forward, right back
    edges = robot.advance(0.2)
    from hw.ioio import Quadrature

    q = [Quadrature(1920), Quadrature(1920)]
    for w in q:
        w.update(0, 0)  # count 0 is AB = 00
    for wheel, ch, level in edges:
        a, b = q[wheel].state >> 1 & 1, q[wheel].state & 1
        q[wheel].update(level if ch == 0 else a, level if ch == 1 else b)
    assert q[0].errors == 0 and q[1].errors == 0
    assert q[0].count == robot.counts[0] > 50 and q[1].count == robot.counts[1] < -50
    rel = robot.rel_angles()
    assert q[0].angle_rad == pytest.approx(rel[0], abs=2 * math.pi / 1920)


def test_the_handshake_refuses_an_unsupported_interface_and_a_silent_board():
    import numpy as np

    from hw.phone import PhoneConfig, PhoneLoop
    from hw.runtime import Runtime
    from hw.transport import LinkLost, TcpLink

    board = hil.SimBoard(hil.SimRobot(np.random.default_rng(0)))
    link = TcpLink.connect("127.0.0.1", board.port)
    board.accept()
    phone = PhoneLoop(Runtime(BALANCE), link, board.robot, config=PhoneConfig(interface_id=b"IOIO9999"))
    with pytest.raises(LinkLost, match="does not support interface"):
        phone.connect(timeout_s=2.0, between=board.pump)
    board.close("test")
    silent = hil.SimBoard(hil.SimRobot(np.random.default_rng(0)))  # accepts, never speaks
    link = TcpLink.connect("127.0.0.1", silent.port)
    with pytest.raises(LinkLost, match="no IOIO handshake within 0.2 s"):
        PhoneLoop(Runtime(BALANCE), link, silent.robot).connect(timeout_s=0.2)
    silent.server.close()


def test_the_real_time_loop_balances_with_its_watchdog_thread():
    r = hil.run_hil_realtime(BALANCE, seconds=2.0, seed=0, start="upright")
    assert r["phone_fault"] == "" and r["max_tilt_deg"] < 5.0
    assert 350 <= r["ticks"] <= 401  # 200 Hz on the wall clock
    assert 4.5 < r["period_ms"]["p50"] < 5.5


def test_phone_and_deploy_commands_end_to_end(tmp_path):
    """``phonebots phone --hil`` in one process, ``deploy`` with telemetry from another:
    the pushed bundle runs, telemetry comes back, a wrong token is refused."""
    import json
    import os
    import socket
    import subprocess
    import sys
    import time

    from behaviours.bundle import write_bundle

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {**os.environ, "PHONEBOTS_TOKEN": "a-test-token-of-some-length"}
    cli = [sys.executable, "-m", "scenarios"]
    phone = subprocess.Popen(
        cli
        + [
            "phone",
            "--hil",
            "--bundle",
            str(tmp_path / "phone.json"),
            "--listen",
            f"127.0.0.1:{port}",
            "--seconds",
            "12",
        ],
        env=env,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        write_bundle(tmp_path / "b.json", BALANCE)
        for _ in range(100):
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
                break
            except OSError:
                time.sleep(0.1)
        log = tmp_path / "log.ndjson"
        deploy = [
            *cli,
            "deploy",
            str(tmp_path / "b.json"),
            "--to",
            f"127.0.0.1:{port}",
            "--telemetry",
            str(log),
            "--seconds",
            "3",
        ]
        done = subprocess.run(deploy, env=env, capture_output=True, text=True, timeout=30)
        assert done.returncode == 0, done.stderr
        records = [json.loads(x) for x in log.read_text().splitlines()]
        assert len(records) > 300 and {"t", "theta", "u_L", "stopped"} <= set(records[-1])
        assert (tmp_path / "phone.json").read_text() == (tmp_path / "b.json").read_text()
        wrong = subprocess.run(
            deploy[:7], env={**env, "PHONEBOTS_TOKEN": "not-the-right-token!"}, capture_output=True, text=True
        )
        assert wrong.returncode == 2 and "unauthenticated: wrong mac" in wrong.stderr
    finally:
        phone.kill()
        phone.wait()


def test_the_hil_command_exit_codes(tmp_path, capsys):
    import json

    from behaviours.bundle import write_bundle
    from scenarios.cli import main

    write_bundle(tmp_path / "good.json", BALANCE)
    assert main(["hil", str(tmp_path / "good.json"), "--start", "upright", "--seconds", "11"]) == 0
    assert json.loads(capsys.readouterr().out)["success"] is True
    write_bundle(tmp_path / "limp.json", bundle_dict([("balance", [0.0] * 5, {})]))  # never stands up
    assert main(["hil", str(tmp_path / "limp.json"), "--seconds", "5"]) == 1
    assert json.loads(capsys.readouterr().out)["stood_up_at_s"] is None
    assert main(["hil", str(tmp_path / "good.json"), "--start", "upright", "--fault", "stall@1"]) == 0
    with pytest.raises(SystemExit) as done:  # refused by argparse, one line, status 2
        main(["hil", str(tmp_path / "good.json"), "--fault", "meteor@1"])
    assert done.value.code == 2
    assert "argument --fault: the kind in 'meteor@1' must be one of" in capsys.readouterr().err
    (tmp_path / "bad.json").write_text("{}")
    assert main(["hil", str(tmp_path / "bad.json")]) == 2


def test_a_diverging_simulation_is_flagged_not_raised(monkeypatch):
    import numpy as np

    real = hil.SimRobot.advance

    def poisoned(self, t_end):
        if t_end > 0.5:
            self.x[2] = np.nan  # what a blown-up integration leaves
        return real(self, t_end)

    monkeypatch.setattr(hil.SimRobot, "advance", poisoned)
    r = hil.run_hil(BALANCE, seconds=2.0, seed=0, start="upright")
    assert not r.success and "not finite" in r.diverged and r.duration_s < 0.6


ZERO = bundle_dict([("balance", [0.0] * 5, {})])  # no control at all


def test_an_upright_start_is_disturbed_so_a_zero_controller_fails():
    """Exactly upright is an equilibrium a zero controller 'holds'; the upright start is
    tilted 5 deg (by the seed, forward or back), so only a controller that rejects it passes."""
    tilts = set()
    for seed in (0, 1, 2, 3):
        r = hil.run_hil(ZERO, seconds=11.0, seed=seed, start="upright")
        tilts.add(r.start_tilt_deg)
        assert not r.success and r.stood_up_at_s is None, r.summary()
    assert tilts == {5.0, -5.0}  # both directions among these seeds
    for bundle in (BALANCE, read_bundle(LEARNED)):  # the LQR and the learned controllers reject it
        for seed in (0, 1, 2, 3):
            r = hil.run_hil(bundle, seconds=11.0, seed=seed, start="upright")
            assert r.success and abs(r.start_tilt_deg) == hil.UPRIGHT_TILT_DEG, (seed, r.summary())


def test_the_hil_command_fails_a_zero_controller_started_upright(tmp_path, capsys):
    import json

    from behaviours.bundle import write_bundle
    from scenarios.cli import main

    write_bundle(tmp_path / "zero.json", ZERO)
    assert main(["hil", str(tmp_path / "zero.json"), "--start", "upright", "--seconds", "11"]) == 1
    out = json.loads(capsys.readouterr().out)
    assert out["success"] is False and out["stood_up_at_s"] is None and abs(out["start_tilt_deg"]) == 5.0
    write_bundle(tmp_path / "lqr.json", BALANCE)
    assert main(["hil", str(tmp_path / "lqr.json"), "--start", "upright", "--seconds", "11"]) == 0


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"seconds": -5.0}, "seconds must be > 0"),
        ({"seconds": 0.0}, "seconds must be > 0"),
        ({"seconds": math.nan}, "seconds must be a finite time"),
        ({"seconds": math.inf}, "seconds must be a finite time"),
        ({"seconds": True}, "seconds must be a finite time"),
        ({"stand_within_s": math.inf}, "stand_within_s must be a finite time"),
        ({"excite": math.nan}, r"excite must be a command step in \[0, 1000\]"),
        ({"excite": math.inf}, r"excite must be a command step"),
        ({"excite": -600.0}, r"excite must be a command step"),
        ({"excite": 10**400}, r"excite must be a command step"),
        ({"faults": [{"kind": "stall", "t_s": 1.0, "duration_s": math.nan}]}, "duration_s must be a finite time"),
        ({"faults": [{"kind": "stall", "t_s": 10**400}]}, "t_s must be a finite time"),
    ],
)
def test_run_hil_refuses_bad_arguments_before_it_runs(kw, message):
    with pytest.raises(ValueError, match=message):
        hil.run_hil(BALANCE, **{"seconds": 1.0, **kw})
