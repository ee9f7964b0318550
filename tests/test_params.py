"""The parameter tables: specs, ranges and their messages."""

from __future__ import annotations

import pytest

from etilc_ros.params import TABLES, ConfigError, ParamSpec, defaults, flatten, validate_section


def test_every_default_validates() -> None:
    for section, table in TABLES.items():
        names = [spec.name for spec in table]
        assert len(names) == len(set(names)), section
        assert validate_section(section, {}) == defaults(section)
        for spec in table:
            assert spec.validate(spec.default, section) == spec.default
            assert spec.description


def test_flatten() -> None:
    assert flatten({"a": {"b": 1, "c": {"d": [1, 2]}}, "e": "x"}) == {"a.b": 1, "a.c.d": [1, 2], "e": "x"}


@pytest.mark.parametrize(
    ("spec", "text"),
    [
        (ParamSpec("x", "float", 1.0, "d", 0.0, 1.0, low_open=True, high_open=True), "(0, 1)"),
        (ParamSpec("x", "float", 1.0, "d", 0.0, None), "[0, inf)"),
        (ParamSpec("x", "float", 1.0, "d", None, 2.5), "(-inf, 2.5]"),
        (ParamSpec("x", "int", 1, "d", 1, 1000), "[1, 1000]"),
        (ParamSpec("x", "float", 1.0, "d"), "any float"),
        (ParamSpec("x", "str", "a", "d", choices=("a", "b")), "one of 'a', 'b'"),
    ],
)
def test_range_text(spec: ParamSpec, text: str) -> None:
    assert spec.range_text() == text


def test_int_accepted_for_float_and_range_checked() -> None:
    spec = ParamSpec("gains.mu", "float", 0.9, "mu", 0.0, 1.0, low_open=True, high_open=True)
    with pytest.raises(ConfigError, match=r"s: gains\.mu must be in \(0, 1\), got 1"):
        spec.validate(1, "s")
    value = ParamSpec("x", "float", 1.0, "d", 0.0, None).validate(3, "s")
    assert value == 3.0 and isinstance(value, float)


def test_fixed_length_array() -> None:
    spec = ParamSpec("v", "float[]", [0.0, 0.0], "d", length=2)
    with pytest.raises(ConfigError, match=r"s: v must have 2 elements, got 3"):
        spec.validate([1.0, 2.0, 3.0], "s")


def test_bool_kind() -> None:
    spec = ParamSpec("flag", "bool", True, "d")
    assert spec.validate(False, "s") is False
    with pytest.raises(ConfigError, match=r"s: flag must be true or false, got 1"):
        spec.validate(1, "s")


def test_string_kind() -> None:
    spec = ParamSpec("name", "str", "", "d")
    with pytest.raises(ConfigError, match=r"s: name must be a string, got 3"):
        spec.validate(3, "s")


def test_unknown_key_lists_the_known_ones() -> None:
    with pytest.raises(ConfigError, match=r"etilc_launcher: unknown key 'domain' \(known: domain_id, localhost_only\)"):
        validate_section("etilc_launcher", {"domain": 3})


def test_int_range() -> None:
    with pytest.raises(ConfigError, match=r"etilc_launcher: domain_id must be in \[0, 232\], got 300"):
        validate_section("etilc_launcher", {"domain_id": 300})
