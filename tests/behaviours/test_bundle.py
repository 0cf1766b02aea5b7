import json

import pytest

from behaviours.bundle import BundleError, bundle_dict, read_bundle, stack_from_bundle, write_bundle
from behaviours.layers import Balance, Forage

BAL = [7694.0, 924.0, 208.0, 27.0, 10000.0]
FOR = [7694, 924, 208, 7694, 924, 208, -300, -300, 600, 0, -600, 0, 27, 10000]


def test_round_trip_builds_the_stack(tmp_path):
    data = bundle_dict([("balance", BAL, {}), ("forage", FOR, {"low_leds": 2})], {"scenario": "forage"})
    path = write_bundle(tmp_path / "b.json", data)
    back = read_bundle(path)
    assert back == data
    stack = stack_from_bundle(back)
    assert [type(layer) for layer in stack.layers] == [Balance, Forage]
    assert stack.layers[1].low == 0.5 and stack.layers[0].params.tolist() == [BAL]


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda d: d.update(version=2), "unsupported version 2"),
        (lambda d: d["layers"][0].update(type="fly"), "layers.0.type: 'fly' is not a layer"),
        (lambda d: d["layers"][0].update(params=[1.0]), "layers.0.params: balance takes 5 numbers"),
        (lambda d: d["layers"][1]["params"].__setitem__(3, 1e12), "layers.1.params.3: must be a finite number"),
        (lambda d: d["layers"][1]["options"].update(speed=3), "layers.1.options.speed: unknown"),
        (lambda d: d["layers"][1]["options"].update(low_leds="two"), "layers.1.options.low_leds: must be int"),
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
    with pytest.raises(BundleError, match="larger than"):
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
