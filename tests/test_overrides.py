"""ninet.overrides: a field's default decides how its text reads (numbers, whole numbers, min:max ranges)."""

import pytest

from ninet.overrides import describe, parse_field, parse_range


def test_ranges_read_either_separator_and_keep_their_order():
    assert parse_range("0.5:2") == (0.5, 2.0) and parse_range("0.5,2") == (0.5, 2.0) and parse_range([1, 3]) == (1.0, 3.0)
    assert parse_range("3:3", int) == (3, 3) and isinstance(parse_range("3:4", int)[0], int)
    for bad in ("2:1", "1", "1:2:3", "a:b", 5, "1.5:2"):
        with pytest.raises(ValueError):
            parse_range(bad, int if bad == "1.5:2" else float)


def test_the_default_decides_the_kind():
    assert parse_field((4, 14), "10:30") == (10, 30)  # a range of whole numbers
    assert parse_field((0.125, 1.0), "0.3:1") == (0.3, 1.0)
    assert parse_field(None, "0.8:1.2", is_range=True) == (0.8, 1.2)
    assert parse_field(0.0, "3") == 3.0 and isinstance(parse_field(0.0, "3"), float)
    assert parse_field(320, "64") == 64 and isinstance(parse_field(320, "64.0"), int)
    for default, bad in ((320, "64.5"), (0.0, "lots"), (0.0, True), ((4, 14), "10")):
        with pytest.raises(ValueError):
            parse_field(default, bad)
    assert parse_field(False, "true") is True and parse_field(True, "False") is False
    with pytest.raises(ValueError):
        parse_field(True, "1")
    assert (describe((4, 14)), describe((0.5, 1.0)), describe(None, True), describe(320), describe(0.2), describe(False)) == (
        "min:max (whole numbers)", "min:max", "min:max", "a whole number", "a number", "true or false")
