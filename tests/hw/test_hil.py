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


# ----------------------------------------------------------------------------- rangers
R_F = hil.Scene().footprint_radius_m
#: the IMU's tilt offset in the bundle's calibration: the balancer's set point leans
#: 0.03 rad, so it rolls forward at about 4 cm/s (a forward offset of k_th 0.03 = 230 cmd)
FORWARD = {"imu": {"tilt_offset_rad": 0.03}}


def _bundle(*layers):
    """The frozen balance layer (the spec's balance eta0 is all zeros: it would not stand)
    and ``layers`` at their spec's eta0, with the forward offset."""
    from behaviours.layers import spec

    return bundle_dict(
        [("balance", list(FROZEN_BALANCE), {})] + [(n, list(spec(n).eta0), {}) for n in layers], calibration=FORWARD
    )


def test_the_scene_footprint_is_the_arenas():
    from arena.world import ArenaConfig

    assert R_F == ArenaConfig.footprint_radius_m


@pytest.mark.parametrize(
    "seed, scene",
    [
        (0, hil.Scene(room_m=(-1.5, -1.5, R_F + 0.5, 1.5))),  # the room's east wall 0.5 m ahead of the rangers
        (1, hil.Scene(boxes_m=[(R_F + 0.5, -1.0, R_F + 0.7, 1.0)])),  # a 2 m long box, no room
        (2, hil.Scene(room_m=(-1.0, -1.0, 2.0, 2.0), start_m=(0.5, 2.0 - R_F - 0.5), heading_deg=90.0)),
    ],
)
def test_the_avoid_bundle_turns_away_from_a_wall_the_balancer_alone_drives_into(seed, scene):
    seconds = 20.0
    avoid = hil.run_hil(_bundle("avoid"), seconds=seconds, seed=seed, start="upright", scene=scene)
    alone = hil.run_hil(_bundle(), seconds=seconds, seed=seed, start="upright", scene=scene)
    # without avoid: straight ahead (no yaw), into the wall within about 12 s
    assert alone.touched_at_s is not None and alone.touched_at_s < 15.0 and not alone.success
    assert abs(alone.yaw_change_deg) < 1.0
    # with avoid: never within 5 cm of touching, turned by more than 60 deg, still balanced
    assert avoid.touched_at_s is None, avoid.summary()
    assert avoid.min_clearance_m > R_F + 0.05
    assert abs(avoid.yaw_change_deg) > 60.0
    assert avoid.success and avoid.max_tilt_after_stand_deg < 5.0 and avoid.phone_fault == ""
    # the layer acted on what the phone read: its front range fell below d_act = 0.30 m
    assert min(r["phone"][1] for r in avoid.ranges) < 0.30 < min(r["phone"][1] for r in avoid.ranges[:20])


def _adc_bound_m(z: float) -> float:
    """How far the phone's reading of ``z`` can be from ``z``: half the ADC's step through
    the curve's steepest slope within it, |dL/dV| = a / (V - v0)^2 (cm/V)."""
    from hw.ioio import ANALOG_MAX, ANALOG_REF_V
    from hw.phone import SHARP_A_V_CM, SHARP_V0_V, volts_from_range

    half = ANALOG_REF_V / ANALOG_MAX / 2
    return SHARP_A_V_CM / (volts_from_range(z) - half - SHARP_V0_V) ** 2 / 100.0 * half


def test_the_phone_reads_the_arena_sensors_ranges_within_the_adc_step():
    """The sim/phone equivalence of the ranger chain: the arena's sensor
    (arena.sensors.range.RangeSensor, same figures and seed) at the poses the HIL took
    its readings gives the HIL's readings; the phone's observation (volts, the 10-bit
    ADC, the analog status over the socket, range_from_volts) carries them within the
    ADC's step."""
    import numpy as np

    from agents.observation import RANGE_MAX_M
    from agents.ranger import RangeParams
    from arena.sensors.range import WALL_RADIUS_M, RangeSensor
    from arena.world import ArenaConfig, World

    W, H = 3.0, 3.0
    wall = W - WALL_RADIUS_M
    box = (1.6, 1.9, 1.9, 2.6)  # beside the path, seen by the left ray as it turns
    # the arena's walls' surfaces are WALL_RADIUS_M inside its floor: the HIL room is them
    scene = hil.Scene(
        room_m=(WALL_RADIUS_M, WALL_RADIUS_M, W - WALL_RADIUS_M, H - WALL_RADIUS_M),
        boxes_m=[box],
        start_m=(wall - R_F - 0.55, 1.5),
    )
    params = RangeParams(seed=7)
    r = hil.run_hil(_bundle("avoid"), seconds=12.0, seed=3, start="upright", scene=scene, ranging=params)
    assert r.touched_at_s is None and len(r.range_readings) > 300  # one every 38.3 ms

    w = World(ArenaConfig(n_robots=1, n_chargers=0, size_m=(W, H), obstacles=(box,), start="upright"), np.random.default_rng(0))
    sensor = None
    held = []
    for t, px, py, psi, z in r.range_readings:
        w.x[0, 6:8], w.x[0, 4] = (px, py), psi
        if sensor is None:
            sensor = RangeSensor(w, params)  # its first reading, at construction
        else:
            sensor.refresh()
        assert sensor.reading[0] == pytest.approx(z, abs=1e-12), t
        held.append((t, tuple(sensor.reading[0])))
    zs = np.array([z for _, z in held])
    assert zs.min() < 0.30 and (zs == RANGE_MAX_M).any() and zs.std(axis=0).min() > 0.02  # a span of readings

    k, errors = 0, []
    for rec in r.ranges:
        while k + 1 < len(held) and held[k + 1][0] <= rec["t"]:
            k += 1
        arena = held[k][1]
        assert rec["sim"] == list(arena)
        for phone, z in zip(rec["phone"], arena):
            errors.append(abs(phone - z))
            assert abs(phone - z) <= _adc_bound_m(z) + 1e-12, (rec, arena)
    assert len(errors) == 3 * r.ticks and 0 < max(errors) < 0.01  # the step is real, and small


def test_without_a_scene_the_rangers_read_nothing_in_range():
    from agents.observation import RANGE_MAX_M

    r = hil.run_hil(BALANCE, seconds=1.0, seed=0, start="upright")
    assert r.ranges and all(rec["phone"] == [RANGE_MAX_M] * 3 and rec["sim"] is None for rec in r.ranges)
    assert r.min_clearance_m is None and r.touched_at_s is None and r.range_readings == []


def test_the_curve_and_its_inverse():
    from agents.observation import RANGE_MAX_M, RANGE_MIN_M
    from hw.phone import SHARP_V0_V, range_from_volts, volts_from_range

    for z in (RANGE_MIN_M, 0.1234, 0.3, 0.5, 0.777, RANGE_MAX_M):
        assert range_from_volts(volts_from_range(z)) == pytest.approx(z, abs=1e-12)
    assert volts_from_range(RANGE_MIN_M) > volts_from_range(0.5) > volts_from_range(RANGE_MAX_M) > SHARP_V0_V
    assert range_from_volts(0.0) == RANGE_MAX_M  # a pin pulled low: nothing in range
    with pytest.raises(ValueError, match=r"within \[0.1, 0.8\] m"):
        volts_from_range(0.05)


@pytest.mark.parametrize(
    "data, message",
    [
        ([1, 2], "a scene is a JSON object"),
        ({"walls": []}, "unknown key 'walls'"),
        ({"room_m": [0, 0, 1]}, r"scene.room_m must be 4 numbers"),
        ({"room_m": [0, 0, 1, float("nan")]}, r"scene.room_m\[3\] must be a finite number"),
        ({"room_m": [0, 0, True, 1]}, r"scene.room_m\[2\] must be a finite number"),
        ({"room_m": [1, 0, 0, 1]}, r"scene.room_m must be \(x_min, y_min, x_max, y_max\)"),
        ({"room_m": [0, 0, 1e9, 1]}, r"within \+-1000"),
        ({"boxes_m": [[1, 1, 2, 2], [1, 1, 2]]}, r"scene.boxes_m\[1\] must be 4 numbers"),
        ({"boxes_m": [[1, 1, 2, 2]] * 257}, "at most 256 boxes"),
        ({"boxes_m": "box"}, "scene.boxes_m must be a list"),
        ({"start_m": [0, "x"]}, r"scene.start_m\[1\]"),
        ({"heading_deg": float("inf")}, "scene.heading_deg must be a finite angle"),
        ({"footprint_radius_m": 0}, r"scene.footprint_radius_m must be in \(0, 1\]"),
        ({"room_m": [1, 1, 2, 2]}, "outside scene.room_m"),
        ({"boxes_m": [[-0.05, -1, 0.3, 1]]}, "starts touching a wall or a box"),
        ({"room_m": [-1, -1, 0.071, 1]}, "starts touching"),
    ],
)
def test_bad_scenes_are_refused_naming_the_field(data, message):
    with pytest.raises(ValueError, match=message):
        hil.Scene.from_data(data)


def test_a_scene_must_be_a_scene_and_bad_ranger_pins_close_the_board():
    import numpy as np

    from hw import ioio
    from hw.transport import TcpLink

    with pytest.raises(ValueError, match="scene must be a hw.hil.Scene"):
        hil.run_hil(BALANCE, seconds=1.0, scene={"room_m": [-1, -1, 1, 1]})
    board = hil.SimBoard(hil.SimRobot(np.random.default_rng(0), start="upright"))
    link = TcpLink.connect("127.0.0.1", board.port)
    board.accept()
    link.send(ioio.set_pin_digital_in(31) + ioio.set_analog_in_sampling(31, True))  # sampled, never opened as analog
    board.pump(expect_total=link.bytes_sent)
    assert board.closed_reason == "protocol error: analog sampling of pin 31, which is not an analog input"
    assert board.robot.commands.tolist() == [0.0, 0.0]
    board.server.close()
    link.close()
