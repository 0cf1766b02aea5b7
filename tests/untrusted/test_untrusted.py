import pytest

from untrusted import MAX_INT, UntrustedError, check_tree, loads, number


@pytest.mark.parametrize(
    "text, path, reason",
    [
        ('{"a": [1, 2, 1e400]}', "$.a[2]", "non-finite number inf"),
        ('{"a": {"b": NaN}}', "$.a.b", "non-finite number NaN"),
        ('[Infinity]', "$[0]", "non-finite number Infinity"),
        ('{"p": [' + "1" * 401 + "]}", "$.p[0]", "integer of 401 digits is beyond"),
        ('{"v": 9007199254740993}', "$.v", "beyond ±9007199254740992"),
        ('{"k": 1, "k": 2}', "$", "repeats the key 'k'"),
        ('{"x": {"odd key": -1e999}}', '$.x["odd key"]', "non-finite"),
        ("[" * 990 + "]" * 990, "$", "nested 990 deep, more than the limit of 32"),
        ('{"a": ', "$", "not JSON"),
    ],
)
def test_bad_fields_are_named_by_their_path(text, path, reason):
    with pytest.raises(UntrustedError, match="^bundle b.json: ") as err:
        loads(text, "bundle b.json")
    assert err.value.path == path and reason in err.value.reason


def test_a_deep_text_is_refused_before_the_parser_recurses():
    text = '{"a": ' * 100_000 + "1" + "}" * 100_000
    with pytest.raises(UntrustedError, match="nested 100000 deep"):
        loads(text, max_bytes=10**7)


def test_brackets_inside_strings_do_not_count_as_depth():
    assert loads('{"s": "[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[\\"[[[[["}', max_depth=2) == {"s": "[" * 38 + '"[[[[['}


def test_size_and_encoding_limits():
    with pytest.raises(UntrustedError, match="11 bytes, more than the limit of 10"):
        loads(b'"123456789"', max_bytes=10)
    with pytest.raises(UntrustedError, match="not UTF-8"):
        loads(b'"\xff"')
    with pytest.raises(UntrustedError, match="must be text, got int"):
        loads(5)


def test_good_input_passes_unchanged():
    data = loads('{"version": 1, "theta": [0.5, -2, 9007199254740992], "ok": true, "n": null}')
    assert data == {"version": 1, "theta": [0.5, -2, MAX_INT], "ok": True, "n": None}


def test_parsed_trees_from_toml_are_checked_too():
    with pytest.raises(UntrustedError, match=r"scenario s.toml: \$.experiment.sigma0\[1\]: non-finite number nan"):
        check_tree({"experiment": {"sigma0": [1.0, float("nan")]}}, "scenario s.toml")


@pytest.mark.parametrize(
    "value, kw, reason",
    [
        (True, {}, "must be a number, got True"),
        ("3", {}, "must be a number, got '3'"),
        (float("inf"), {}, "must be a finite number, got inf"),
        (2.5, {"integer": True}, "must be an integer, got 2.5"),
        (0, {"minimum": 1}, "must lie in [1, inf], got 0"),
        (10**400, {"maximum": 5}, "must lie in [-inf, 5], got an integer of about 401 digits"),
    ],
)
def test_number_refuses_bools_non_finite_and_out_of_range(value, kw, reason):
    with pytest.raises(UntrustedError) as err:
        number(value, "scenario s.toml", "$.experiment.horizon", **kw)
    assert err.value.path == "$.experiment.horizon" and err.value.reason == reason


def test_number_accepts_integral_floats_as_integers():
    assert number(3.0, "x", "$.n", integer=True) == 3 and isinstance(number(3.0, "x", "$.n", integer=True), int)


def test_the_depth_check_is_linear_even_for_unterminated_strings():
    """An unterminated string full of escaped quotes once made the pre-check rescan the
    rest of the text at every quote (21 s for 80 KB); 1 MB now takes well under a second."""
    import time

    text = '"' + '\\"' * 500_000
    start = time.perf_counter()
    with pytest.raises(UntrustedError, match="not JSON"):
        loads(text, max_bytes=2 << 20)
    assert time.perf_counter() - start < 2.0
