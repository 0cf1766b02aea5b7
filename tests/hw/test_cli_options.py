"""Every numeric option of ``phonebots hil | identify | deploy | phone`` is checked
before anything runs: a non-finite or out-of-range value gets one line on stderr
naming the option and exit status 2, never a traceback, a run or a hang.

``HOSTILE`` is the corpus: name -> (argv, with ``{good}``, ``{log}`` and ``{out}``
filled in by the test, and the option the error must name).
"""

import json

import pytest

from arena.scenario import FROZEN_BALANCE
from behaviours.bundle import bundle_dict, write_bundle

TO = "127.0.0.1:9"  # nothing listens there: a value that got through would fail later, differently
HOSTILE = {
    "hil --seconds -5": (["hil", "{good}", "--seconds", "-5"], "--seconds"),
    "hil --seconds 0": (["hil", "{good}", "--seconds", "0"], "--seconds"),
    "hil --seconds nan": (["hil", "{good}", "--seconds", "nan"], "--seconds"),
    "hil --seconds inf": (["hil", "{good}", "--seconds", "inf"], "--seconds"),
    "hil --seconds 1e9": (["hil", "{good}", "--seconds", "1e9"], "--seconds"),
    "hil --excite nan": (["hil", "{good}", "--excite", "nan"], "--excite"),
    "hil --excite inf": (["hil", "{good}", "--excite", "inf"], "--excite"),
    "hil --excite -600": (["hil", "{good}", "--excite", "-600"], "--excite"),
    "hil --excite 1e6": (["hil", "{good}", "--excite", "1e6"], "--excite"),
    "hil --seed -1": (["hil", "{good}", "--seed", "-1"], "--seed"),
    "hil --seed 1.5": (["hil", "{good}", "--seed", "1.5"], "--seed"),
    "hil --fault stall@nan": (["hil", "{good}", "--fault", "stall@nan"], "--fault"),
    "hil --fault stall@inf": (["hil", "{good}", "--fault", "stall@inf"], "--fault"),
    "hil --fault stall@-1": (["hil", "{good}", "--fault", "stall@-1"], "--fault"),
    "hil --fault meteor@1": (["hil", "{good}", "--fault", "meteor@1"], "--fault"),
    "identify --r nan": (["identify", "{log}", "--bundle", "{good}", "--out", "{out}", "--r", "nan"], "--r"),
    "identify --r inf": (["identify", "{log}", "--bundle", "{good}", "--out", "{out}", "--r", "inf"], "--r"),
    "identify --r -1": (["identify", "{log}", "--bundle", "{good}", "--out", "{out}", "--r", "-1"], "--r"),
    "identify --r 0": (["identify", "{log}", "--bundle", "{good}", "--out", "{out}", "--r", "0"], "--r"),
    "identify --q nan": (
        ["identify", "{log}", "--bundle", "{good}", "--out", "{out}", "--q", "nan,0.1,0.05,0.05"],
        "--q",
    ),
    "identify --q -1": (["identify", "{log}", "--bundle", "{good}", "--out", "{out}", "--q=-1,0.1,0.05,0.05"], "--q"),
    "identify --q inf": (
        ["identify", "{log}", "--bundle", "{good}", "--out", "{out}", "--q", "inf,0.1,0.05,0.05"],
        "--q",
    ),
    "identify --q 3 numbers": (["identify", "{log}", "--bundle", "{good}", "--out", "{out}", "--q", "1,1,1"], "--q"),
    "deploy --seconds nan": (["deploy", "{good}", "--to", TO, "--telemetry", "{out}", "--seconds", "nan"], "--seconds"),
    "deploy --seconds -5": (["deploy", "{good}", "--to", TO, "--telemetry", "{out}", "--seconds", "-5"], "--seconds"),
    "deploy --seconds inf": (["deploy", "{good}", "--to", TO, "--telemetry", "{out}", "--seconds", "inf"], "--seconds"),
    "deploy --to port 99999": (["deploy", "{good}", "--to", "127.0.0.1:99999"], "--to"),
    "deploy --to port -1": (["deploy", "{good}", "--to", "127.0.0.1:-1"], "--to"),
    "hil --scene nan": (["hil", "{good}", "--scene", "{scene_nan}"], "--scene"),
    "hil --scene unknown key": (["hil", "{good}", "--scene", "{scene_key}"], "--scene"),
    "hil --scene start in the wall": (["hil", "{good}", "--scene", "{scene_touch}"], "--scene"),
    "hil --scene not JSON": (["hil", "{good}", "--scene", "{log}"], "--scene"),
    "hil --scene missing": (["hil", "{good}", "--scene", "{out}"], "--scene"),
    "phone --seconds nan": (["phone", "--hil", "--bundle", "{out}", "--seconds", "nan"], "--seconds"),
    "phone --seconds -5": (["phone", "--hil", "--bundle", "{out}", "--seconds", "-5"], "--seconds"),
    "phone --listen port 99999": (["phone", "--hil", "--bundle", "{out}", "--listen", "127.0.0.1:99999"], "--listen"),
}


def fill(argv: list[str], files: dict) -> list[str]:
    return [a.format(**files) for a in argv]


@pytest.fixture
def files(tmp_path):
    write_bundle(tmp_path / "good.json", bundle_dict([("balance", list(FROZEN_BALANCE), {})]))
    rec = {"stamp": 0.0, "theta": 0.0, "theta_dot": 0.0, "phi_dot_L": 0.0, "phi_dot_R": 0.0, "u_L": 0, "u_R": 0}
    (tmp_path / "log.ndjson").write_text(
        "".join(json.dumps({"t": 0.005 * k, **rec, "stopped": ""}) + "\n" for k in range(3))
    )
    scenes = {
        "scene_nan": '{"room_m": [-1, -1, NaN, 1]}',
        "scene_key": '{"room_m": [-1, -1, 1, 1], "walls": []}',
        "scene_touch": '{"room_m": [-1, -1, 0.05, 1]}',  # the wall 5 cm from the axle: inside the footprint
    }
    for name, text in scenes.items():
        (tmp_path / f"{name}.json").write_text(text)
    return {
        "good": tmp_path / "good.json",
        "log": tmp_path / "log.ndjson",
        "out": tmp_path / "out.json",
        **{name: tmp_path / f"{name}.json" for name in scenes},
    }


@pytest.mark.parametrize("name", list(HOSTILE))
def test_a_bad_numeric_option_is_one_line_naming_it_and_status_2(files, capsys, monkeypatch, name):
    from scenarios.cli import main

    monkeypatch.setenv("PHONEBOTS_TOKEN", "a-token-of-enough-characters")
    argv, option = HOSTILE[name]
    with pytest.raises(SystemExit) as done:  # refused by argparse, before anything runs
        main(fill(argv, files))
    assert done.value.code == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and f"argument {option}" in lines[0] and "Traceback" not in err, err
    assert lines[0].startswith(f"phonebots {argv[0]}: error: ")
    assert not files["out"].exists()  # nothing was written or started


@pytest.mark.parametrize(
    "argv",
    [
        ["hil", "x.json", "--seconds", "3600", "--excite", "1000", "--seed", "4294967295", "--fault", "stall@3600"],
        ["hil", "x.json", "--seconds", "0.001", "--excite", "0", "--seed", "0", "--fault", "corrupt@0"],
        ["identify", "log", "--bundle", "b", "--r", "1e6", "--q", "0,0,0,1e6"],
        ["deploy", "b", "--to", "localhost:65535", "--seconds", "3600"],
        ["deploy", "b", "--to", "localhost"],
        ["phone", "--bundle", "b", "--listen", "0.0.0.0:0", "--seconds", "604800"],
    ],
)
def test_the_bounds_themselves_are_accepted(argv):
    import argparse

    from hw.cli import add_parsers

    parser = argparse.ArgumentParser(prog="phonebots")
    add_parsers(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    assert args.command == argv[0]


def test_parsed_values_reach_the_commands_as_numbers():
    import argparse

    from hw.cli import add_parsers

    parser = argparse.ArgumentParser(prog="phonebots")
    add_parsers(parser.add_subparsers(dest="command", required=True))
    a = parser.parse_args(["hil", "b", "--seconds", "12.5", "--fault", "stall@1", "--fault", "drop_link@2.5"])
    assert a.seconds == 12.5
    assert a.fault == [{"kind": "stall", "t_s": 1.0}, {"kind": "drop_link", "t_s": 2.5}]
    d = parser.parse_args(["deploy", "b", "--to", "example.org:9000"])
    assert d.to == ("example.org", 9000)
    assert parser.parse_args(["deploy", "b", "--to", "example.org"]).to == ("example.org", None)
    assert parser.parse_args(["phone", "--bundle", "b"]).seconds is None  # until stopped
    q = parser.parse_args(["identify", "log", "--bundle", "b", "--q", "1,0.1,0.05,0.05", "--r", "1e-5"])
    assert q.q == (1.0, 0.1, 0.05, 0.05) and q.r == 1e-5


def test_a_scene_file_reaches_the_hil_and_a_contact_fails_it(files, tmp_path, capsys):
    from scenarios.cli import main

    (tmp_path / "wall.json").write_text('{"room_m": [-1.5, -1.5, 0.3, 1.5], "heading_deg": 0}')
    wall = ["--start", "upright", "--seconds", "12", "--scene", str(tmp_path / "wall.json")]
    assert main(["hil", str(files["good"]), *wall]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["success"] and out["touched_at_s"] is None and out["min_clearance_m"] == pytest.approx(0.3, abs=0.02)
    # an IMU offset of 0.03 rad rolls the balancer forward (about 4 cm/s): into the wall
    drifting = bundle_dict([("balance", list(FROZEN_BALANCE), {})], calibration={"imu": {"tilt_offset_rad": 0.03}})
    write_bundle(tmp_path / "drifting.json", drifting)
    assert main(["hil", str(tmp_path / "drifting.json"), *wall]) == 1
    out = json.loads(capsys.readouterr().out)
    assert not out["success"] and 0 < out["touched_at_s"] < 12.0
