"""Hostile bundle files: each is refused by ``read_bundle`` with a one-line
:class:`BundleError` naming the bad field, and by every other way in (the bridge's
``check_bundle`` on a parsed dict, ``parse_bundle`` on the bytes, the runtime, the
``phonebots hil | identify | deploy`` commands) without a traceback.

``HOSTILE`` is the corpus: name -> (builder of the file's bytes, the JSON path or text
the error must name). An attacker who can write the file can also recompute the
content hash, so every case but the hash cases carries a matching hash: what refuses
it is the validation, not the hash.
"""

import hashlib
import json

import pytest

from behaviours.bundle import bundle_dict

BAL = [7694.0, 924.0, 208.0, 27.0, 10000.0]
FOR = [7694, 924, 208, 7694, 924, 208, -300, -300, 600, 0, -600, 0, 27, 10000]
MAT = [7694.0, 924.0, 208.0, 7694.0, 924.0, 208.0, -300.0, -300.0, 600.0, 0.0, -600.0, 0.0, 27.0, 10000.0]
HUGE = 10**400  # an integer no float can hold


def good() -> dict:
    return bundle_dict(
        [("balance", BAL, {}), ("forage", FOR, {"low_leds": 1}), ("mate", MAT, {"retries": 2})], {"scenario": "t"}
    )


def _canonical_hash(body_text: str) -> str:
    return hashlib.sha256(body_text.encode()).hexdigest()


def _canonical(data: dict) -> str:
    body = {k: data[k] for k in ("format", "version", "layers", "calibration", "source") if k in data}
    return json.dumps(body, sort_keys=True, separators=(",", ":"))


def _rehashed(change) -> bytes:
    """The good bundle changed by ``change`` with its hash recomputed (as an attacker
    would: the hash is no secret)."""
    data = good()
    change(data)
    data["hash"] = _canonical_hash(_canonical(data))
    return json.dumps(data).encode()


def _set(*path_value):
    *path, value = path_value

    def change(data):
        node = data
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value

    return change


def _no_hash(flip: bool) -> bytes:
    data = good()
    if flip:
        data["layers"][0]["params"][0] = -data["layers"][0]["params"][0]  # the balance gain sign-flipped
    del data["hash"]
    return json.dumps(data).encode()


def _deep_source(depth: int) -> bytes:
    """``source`` holding ``depth`` nested lists, its hash computed on the canonical text
    (built as text: hashing it with json would itself recurse that deep)."""
    data = good()
    data["source"] = {"deep": "PLACEHOLDER"}
    deep = "[" * depth + "]" * depth
    data["hash"] = _canonical_hash(_canonical(data).replace('"PLACEHOLDER"', deep))
    return json.dumps(data).replace('"PLACEHOLDER"', deep).encode()


def _repeated_params() -> bytes:
    """Layer 0 names ``params`` twice: sign-flipped gains, then the hashed ones. A
    last-wins parser checks the hash of the second, a first-wins one runs the first."""
    text = json.dumps(good(), separators=(",", ":"))
    flipped = '"type":"balance","params":[-7694.0,-924.0,-208.0,27.0,10000.0],'
    return text.replace('"type":"balance",', flipped, 1).encode()


def _deep_text(depth: int) -> bytes:
    return ('{"format": "phonebots-bundle", "version": 1, "source": ' + "[" * depth + "]" * depth + "}").encode()


HOSTILE = {
    "params 10**400": (lambda: _rehashed(_set("layers", 0, "params", 0, HUGE)), "$.layers[0].params[0]"),
    "params -10**400": (lambda: _rehashed(_set("layers", 1, "params", 5, -HUGE)), "$.layers[1].params[5]"),
    "int option 10**400": (
        lambda: _rehashed(_set("layers", 1, "options", "low_leds", HUGE)),
        "$.layers[1].options.low_leds",
    ),
    "float option 10**400": (
        lambda: _rehashed(_set("layers", 2, "options", "d_thre", HUGE)),
        "$.layers[2].options.d_thre",
    ),
    "int calibration 10**400": (
        lambda: _rehashed(_set("calibration", "motor", "counts_per_rev", HUGE)),
        "$.calibration.motor.counts_per_rev",
    ),
    "float calibration 10**400": (
        lambda: _rehashed(_set("calibration", "thresholds", "stale_s", HUGE)),
        "$.calibration.thresholds.stale_s",
    ),
    "hash missing, gain sign-flipped": (lambda: _no_hash(True), "$.hash: missing"),
    "hash missing, unchanged": (lambda: _no_hash(False), "$.hash: missing"),
    "version true": (lambda: _rehashed(_set("version", True)), "$.version: must be an integer, got True"),
    "version 1.0": (lambda: _rehashed(_set("version", 1.0)), "$.version: must be an integer, got 1.0"),
    "source nested 990 deep": (lambda: _deep_source(990), "nested 992 deep, more than the limit of 16"),
    "params key repeated": (_repeated_params, "$.layers[0]: repeats the key 'params'"),
    "params 1e400": (lambda: json.dumps(good()).replace("7694.0", "1e400", 1).encode(), "$.layers[0].params[0]"),
    "calibration NaN": (lambda: json.dumps(good()).replace('"stale_s": 0.012', '"stale_s": NaN').encode(), "stale_s"),
    "params bool": (lambda: _rehashed(_set("layers", 0, "params", 1, True)), "$.layers[0].params[1]: must be a number"),
    "option bool": (lambda: _rehashed(_set("layers", 1, "options", "low_leds", True)), "$.layers[1].options.low_leds"),
    "calibration bool": (
        lambda: _rehashed(_set("calibration", "motor", "encoder_sign_L", True)),
        "$.calibration.motor.encoder_sign_L",
    ),
    "calibration 2**60": (
        lambda: _rehashed(_set("calibration", "motor", "counts_per_rev", 2**60)),
        "$.calibration.motor.counts_per_rev",
    ),
    "params nested 990 deep": (
        lambda: json.dumps(good()).replace("7694.0", "[" * 990 + "]" * 990, 1).encode(),
        "nested 994 deep, more than the limit of 16",
    ),
    "text nested 100000 deep": (lambda: _deep_text(100_000), "nested 100001 deep"),
}


# ---------------------------------------------------------------- the tests


@pytest.mark.parametrize("name", list(HOSTILE))
def test_read_bundle_refuses_each_hostile_file_naming_the_field(tmp_path, name):
    from behaviours.bundle import BundleError, read_bundle

    build, names = HOSTILE[name]
    f = tmp_path / "hostile.json"
    f.write_bytes(build())
    with pytest.raises(BundleError) as err:
        read_bundle(f)
    text = str(err.value)
    assert names in text and text.startswith(f"{f}: ") and "\n" not in text
    assert isinstance(err.value, ValueError) and err.value.path.startswith("$")


@pytest.mark.parametrize("name", list(HOSTILE))
def test_parse_bundle_and_check_bundle_refuse_each_hostile_body(name):
    """``parse_bundle`` (the bytes, as a pushed body) and ``check_bundle`` on what a plain
    ``json.loads`` makes of them (a caller that parsed on its own: the bridge today)."""
    from behaviours.bundle_format import BundleError, check_bundle, parse_bundle

    build, names = HOSTILE[name]
    raw = build()
    with pytest.raises(BundleError) as err:
        parse_bundle(raw)
    assert names in str(err.value)
    try:
        data = json.loads(raw)
    except (ValueError, RecursionError):
        return  # plain json cannot even parse it: nothing to check
    if "repeated" in name:  # plain json keeps the last value and hides the attack: use parse_bundle
        check_bundle(data)
        return
    with pytest.raises(BundleError):
        check_bundle(data)


def test_the_runtime_refuses_a_deep_source_instead_of_recursing():
    from behaviours.bundle_format import BundleError
    from hw.runtime import Runtime

    data = good()
    deep = []
    for _ in range(989):
        deep = [deep]
    data["source"] = {"deep": deep}  # made in code: the hash would take json 990 levels deep
    with pytest.raises(BundleError, match=r"\$\.source\.deep(\[0\])*: nested more than the limit of 16"):
        Runtime(data)


def test_a_bundle_of_the_depth_limit_still_passes():
    from behaviours.bundle_format import MAX_DEPTH, parse_bundle

    raw = _deep_source(MAX_DEPTH - 2)  # the root, source, then the lists
    assert parse_bundle(raw)["source"]["deep"] is not None
    with pytest.raises(ValueError, match="limit of 16"):
        parse_bundle(_deep_source(MAX_DEPTH - 1))


def test_the_good_bundle_passes_every_way_in(tmp_path):
    from behaviours.bundle import read_bundle, stack_from_bundle, write_bundle
    from behaviours.bundle_format import check_bundle, parse_bundle
    from hw.runtime import Runtime

    data = good()
    path = write_bundle(tmp_path / "g.json", data)
    assert read_bundle(path) == data == parse_bundle(path.read_bytes())
    check_bundle(data)
    stack_from_bundle(data)
    Runtime(data)


NUMBER_CASES = [n for n in HOSTILE if "10**400" in n]


@pytest.mark.parametrize("command", ["hil", "identify", "deploy"])
@pytest.mark.parametrize("name", NUMBER_CASES)
def test_the_commands_refuse_a_huge_integer_in_one_line(tmp_path, capsys, monkeypatch, command, name):
    """``phonebots hil | identify | deploy BUNDLE``: exit status 2, one line on stderr
    naming the field, no traceback (an escaping exception would fail the test)."""
    from scenarios.cli import main

    build, names = HOSTILE[name]
    f = tmp_path / "hostile.json"
    f.write_bytes(build())
    log = tmp_path / "log.ndjson"
    rec = {"stamp": 0.0, "theta": 0.0, "theta_dot": 0.0, "phi_dot_L": 0.0, "phi_dot_R": 0.0, "u_L": 0, "u_R": 0}
    log.write_text("".join(json.dumps({"t": 0.005 * k, **rec, "stopped": ""}) + "\n" for k in range(3)))
    monkeypatch.setenv("PHONEBOTS_TOKEN", "a-token-of-enough-characters")
    argv = {
        "hil": ["hil", str(f), "--seconds", "1"],
        "identify": ["identify", str(log), "--bundle", str(f)],
        "deploy": ["deploy", str(f), "--to", "127.0.0.1:9"],
    }[command]
    assert main(argv) == 2
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("phonebots: error: ") and names in lines[0], cap.err
    assert "Traceback" not in cap.err and cap.out == ""
