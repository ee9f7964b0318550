"""YAML typed as rcl types a ROS 2 parameter file: parameter files (etilc_ros.config) and motion files
(etilc_ros.motion) alike.
"""

from __future__ import annotations

import math
import re

import yaml

from etilc_ros.params import ConfigError

# A parameter file must mean the same to `etilc offline` (PyYAML) as to the nodes (rcl's
# parser, rcl_yaml_param_parser/src/parse.c `get_value`). PyYAML types plain scalars by YAML
# 1.1 (`1e-3` is a string there, `1_000` and `1:30` are integers, `2024-01-01` a date); rcl
# types each plain scalar itself: a bool word, else an integer if strtol(base 0) takes all of
# it, else a float if strtod does, else a string; a quoted scalar is always a string. The
# loader below keeps PyYAML's structure and applies rcl's typing to the plain scalars.
_RCL_TRUE = frozenset("Y y yes Yes YES true True TRUE on On ON".split())
_RCL_FALSE = frozenset("N n no No NO false False FALSE off Off OFF".split())
_RCL_SPECIAL_FLOATS = {f"{sign}.{word}": float(f"{sign or '+'}{word}") for sign in ("", "+", "-")
                       for word in ("inf", "Inf", "INF")}
_RCL_SPECIAL_FLOATS.update({".nan": math.nan, ".NaN": math.nan, ".NAN": math.nan})
_STRTOL = re.compile(r"\s*([+-]?)(0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)")
_STRTOD_DEC = re.compile(r"\s*[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")
_STRTOD_HEX = re.compile(r"\s*[+-]?0[xX]([0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)([pP][+-]?\d+)?")
_STRTOD_WORD = re.compile(r"\s*[+-]?(inf|infinity|nan(\([0-9A-Za-z_]*\))?)", re.IGNORECASE)
_INT64 = 2**63


class _Plain(str):
    """An unquoted YAML scalar (plain or block), still to be typed the way rcl types it."""


class _RosParameterLoader(yaml.SafeLoader):
    """PyYAML's safe loader with no implicit typing: every unquoted scalar comes out as `_Plain`."""


_RosParameterLoader.yaml_implicit_resolvers = {}


def _construct_str(loader: yaml.SafeLoader, node: yaml.ScalarNode) -> str:
    value = loader.construct_scalar(node)
    return str(value) if node.style in ("'", '"') else _Plain(value)  # rcl: only quotes make a string


_RosParameterLoader.add_constructor("tag:yaml.org,2002:str", _construct_str)


def rcl_scalar(text: str) -> bool | int | float | str:
    """The value rcl's parameter parser gives an unquoted scalar `text` (see above)."""
    if text in _RCL_TRUE:
        return True
    if text in _RCL_FALSE:
        return False
    match = _STRTOL.fullmatch(text)
    if match is not None:
        digits = match.group(2)
        if digits[:2] in ("0x", "0X"):
            number = int(digits, 16)
        elif digits.startswith("0"):
            number = int(digits, 8)
        else:
            number = int(digits)
        number = -number if match.group(1) == "-" else number
        if -_INT64 <= number < _INT64:  # strtol: out of range is ERANGE, and rcl tries strtod
            return number
    if text in _RCL_SPECIAL_FLOATS:
        return _RCL_SPECIAL_FLOATS[text]
    if _STRTOD_DEC.fullmatch(text) or _STRTOD_WORD.fullmatch(text):
        word = _STRTOD_WORD.fullmatch(text)
        if word is not None and word.group(1).lower().startswith("nan"):
            return math.nan
        value = float(text)
    elif _STRTOD_HEX.fullmatch(text):
        body = text.strip()
        value = float.fromhex(body if re.search(r"[pP]", body) else body + "p0")
    else:
        return text
    mantissa = re.sub(r"[eEpP].*", "", text)
    overflow = math.isinf(value) and not _STRTOD_WORD.fullmatch(text)
    underflow = value == 0.0 and re.search(r"[1-9a-fA-F]", re.sub(r"^\s*[+-]?0[xX]", "", mantissa)) is not None
    return text if overflow or underflow else value  # strtod's ERANGE: rcl keeps the string


def _typed(node: object) -> object:
    if isinstance(node, dict):
        return {str(key): _typed(value) for key, value in node.items()}
    if isinstance(node, list):
        return [_typed(value) for value in node]
    if isinstance(node, _Plain):
        if node == "":
            raise ConfigError("a key has no value (an empty scalar is no parameter value)")
        return rcl_scalar(str(node))
    return node


def load_ros_yaml(text: str) -> object:
    """A YAML document typed as rcl types a ROS 2 parameter file (`1e-3` is a float, `'5'` a string)."""
    return _typed(yaml.load(text, Loader=_RosParameterLoader))  # noqa: S506 - a SafeLoader subclass
