"""Write parsed TOML data (dicts, lists, strings, numbers, booleans) back as TOML text.

Only what scenario and vehicle files hold: tables, arrays of tables, arrays of
scalars or arrays. Floats are written with repr (exact round trip). `dumps` checks
that the text reads back to the same data.
"""
from __future__ import annotations

import json
import math
import re
import tomllib
from typing import Any

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(key: str) -> str:
    return key if _BARE_KEY.match(key) else json.dumps(key)


def _value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        return repr(value)  # 'inf', '-inf' and every finite repr are valid TOML floats
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string
    if isinstance(value, list):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"cannot write a {type(value).__name__} as TOML")


def _is_table_array(value: Any) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, dict) for v in value)


def _table(data: dict[str, Any], path: list[str], lines: list[str]) -> None:
    for key, value in data.items():
        if not isinstance(value, dict) and not _is_table_array(value):
            lines.append(f"{_key(key)} = {_value(value)}")
    for key, value in data.items():
        sub = [*path, _key(key)]
        if isinstance(value, dict):
            lines.append(f"\n[{'.'.join(sub)}]")
            _table(value, sub, lines)
        elif _is_table_array(value):
            for item in value:
                lines.append(f"\n[[{'.'.join(sub)}]]")
                _table(item, sub, lines)


def dumps(data: dict[str, Any]) -> str:
    lines: list[str] = []
    _table(data, [], lines)
    text = "\n".join(lines).lstrip("\n") + "\n"
    if tomllib.loads(text) != data:
        raise ValueError("internal error: the TOML written does not read back to the same data")
    return text

