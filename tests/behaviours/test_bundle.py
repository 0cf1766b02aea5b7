import json

import pytest

from behaviours.bundle import BundleError, bundle_dict, read_bundle, stack_from_bundle, write_bundle
from behaviours.stack import LAYER_CLASSES

Balance, Forage = LAYER_CLASSES["balance"], LAYER_CLASSES["forage"]

BAL = [7694.0, 924.0, 208.0, 27.0, 10000.0]
FOR = [7694, 924, 208, 7694, 924, 208, -300, -300, 600, 0, -600, 0, 27, 10000]


def test_round_trip_builds_the_stack(tmp_path):
    data = bundle_dict([("balance", BAL, {}), ("forage", FOR, {"low_leds": 2})], {"scenario": "forage"})
    path = write_bundle(tmp_path / "b.json", data)
    back = read_bundle(path)
    assert back == data
    stack = stack_from_bundle(back)
    assert [type(layer) for layer in stack.layers] == [Balance, Forage]
    assert stack.layers[1].low_leds == 2 and stack.layers[0].params.tolist() == [BAL]


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda d: d.update(version=2), r"\$.version: unsupported version 2"),
        (lambda d: d["layers"][0].update(type="fly"), r"\$.layers\[0\].type: 'fly' is not a layer"),
        (lambda d: d["layers"][0].update(params=[1.0]), r"\$.layers\[0\].params: balance takes 5 numbers"),
        (lambda d: d["layers"][1]["params"].__setitem__(3, 1e12), r"\$.layers\[1\].params\[3\]: must be a finite"),
        (lambda d: d["layers"][1]["options"].update(speed=3), r"\$.layers\[1\].options.speed: unknown"),
        (lambda d: d["layers"][1]["options"].update(low_leds="two"), r"\$.layers\[1\].options.low_leds: must be a number in \[0, 4\], got 'two'"),
        (lambda d: d.update(extra=1), "unknown keys"),
        (lambda d: d.update(layers=[]), "1 to 16 layers"),
    ],
)
def test_bad_bundles_are_rejected_with_the_key(tmp_path, change, message):
    data = bundle_dict([("balance", BAL, {}), ("forage", FOR, {})])
    change(data)
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(data))
    with pytest.raises(BundleError, match=message):
        read_bundle(f)


def test_files_that_are_not_bundles(tmp_path):
    f = tmp_path / "x.json"
    f.write_text(
        '{"format": "phonebots-bundle", "version": 1, "layers": [{"type": "balance", "params": [NaN, 0, 0, 0, 0]}]}'
    )
    with pytest.raises(BundleError, match="non-finite number NaN"):
        read_bundle(f)
    f.write_text("not json")
    with pytest.raises(BundleError, match="not JSON"):
        read_bundle(f)
    f.write_bytes(b" " * 1_000_001)
    with pytest.raises(BundleError, match="larger than the limit of 1000000 bytes"):
        read_bundle(f)
    with pytest.raises(BundleError, match="cannot read"):
        read_bundle(tmp_path / "missing.json")


def test_a_changed_bundle_fails_its_hash(tmp_path):
    data = bundle_dict([("balance", BAL, {})])
    data["layers"][0]["params"][0] = 1.0  # changed after it was written
    f = tmp_path / "t.json"
    f.write_text(json.dumps(data))
    with pytest.raises(BundleError, match="hash does not match"):
        read_bundle(f)


# ---------------------------------------------------------------- property-based fuzzing
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from behaviours.bundle_format import content_hash  # noqa: E402

MAT = [7694.0, 924.0, 208.0, 7694.0, 924.0, 208.0, -300.0, -300.0, 600.0, 0.0, -600.0, 0.0, 27.0, 10000.0]
GOOD = bundle_dict([("balance", BAL, {}), ("forage", FOR, {"low_leds": 1}), ("mate", MAT, {"retries": 2})])
GOOD_TEXT = json.dumps(GOOD, indent=2).encode()
JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
    max_leaves=8,
)


def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, prefix + (i,))


PATHS = [p for p in _paths(GOOD) if p and p[0] != "hash"]


def _read(tmp_path, raw: bytes):
    f = tmp_path / "fuzz.json"
    f.write_bytes(raw)
    try:
        return read_bundle(f)
    except BundleError:
        return None


@settings(max_examples=150, deadline=None)
@given(cut=st.integers(0, len(GOOD_TEXT) - 1), pos=st.integers(0, len(GOOD_TEXT) - 1), byte=st.integers(0, 255))
def test_truncated_or_flipped_bundles_are_refused_or_unchanged(tmp_path_factory, cut, pos, byte):
    tmp = tmp_path_factory.mktemp("fuzz")
    got = _read(tmp, GOOD_TEXT[:cut])
    assert got is None or got == GOOD  # only a cut in trailing whitespace can pass
    flipped = bytearray(GOOD_TEXT)
    flipped[pos] = byte
    got = _read(tmp, bytes(flipped))
    assert got is None or got == GOOD  # a flip that passes changed only whitespace


@settings(max_examples=200, deadline=None)
@given(where=st.sampled_from(PATHS), value=JSON_VALUES)
def test_rehashed_mutations_never_crash_and_what_passes_runs(tmp_path_factory, where, value):
    """An attacker who recomputes the hash: a mutated bundle is refused with a
    BundleError, or it is a bundle the simulator and the phone runtime can both run."""
    from agents.observation import OBSERVATION_NAMES
    from hw.runtime import Runtime

    data = json.loads(GOOD_TEXT)
    node = data
    for key in where[:-1]:
        node = node[key]
    node[where[-1]] = value
    try:
        data["hash"] = content_hash(data)
    except (ValueError, TypeError):
        return  # not even serializable as strict JSON: nothing to send
    got = _read(tmp_path_factory.mktemp("fuzz"), json.dumps(data).encode())
    if got is None:
        return
    stack_from_bundle(got)
    rt = Runtime(got)
    tick = rt.step([0.01] * len(OBSERVATION_NAMES), 0.0, 0.0)
    assert all(abs(m) <= 1000.0 for m in tick.motors)
