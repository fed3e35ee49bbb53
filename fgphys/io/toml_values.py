"""Checked readers of a parsed TOML file's values: each returns the value or raises the
InputError that names the key, the file and what was wanted."""

from __future__ import annotations

import math

from fgphys.errors import InputError


def table(data: dict, key: str, source: str) -> dict:
    value = data.get(key, {})
    if not isinstance(value, dict):
        raise InputError(f"'{key}' must be a table ([{key}])", source)
    return value


def no_unknown(table: dict, known: set[str], prefix: str, source: str) -> None:
    for key in table:
        if key not in known:
            raise InputError(f"unknown key '{prefix}{key}' (known: {', '.join(sorted(known))})", source)


def is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def positive(table: dict, key: str, prefix: str, source: str) -> float | None:
    if key not in table:
        return None
    value = table[key]
    if not is_number(value) or not math.isfinite(value) or value <= 0:
        raise InputError(f"{prefix}.{key}: expected a positive number, got {value!r}", source)
    return float(value)


def number(value, name: str, source: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"{name}: expected a number, got {value!r}", source)
    value = float(value)
    if not math.isfinite(value):
        raise InputError(f"{name}: {value} is not finite", source)
    return value


def vector(value, name: str, source: str) -> tuple[float, ...]:
    if not isinstance(value, list):
        raise InputError(f"{name}: expected a list of numbers, got {value!r}", source)
    return tuple(number(x, name, source) for x in value)


def pair(value, name: str, source: str) -> tuple[float, float]:
    if (not isinstance(value, list) or len(value) != 2
            or not all(is_number(x) and math.isfinite(x) for x in value)):
        raise InputError(f"{name}: expected two numbers, got {value!r}", source)
    return float(value[0]), float(value[1])


def names(raw, known, unknown: str, name: str, source: str) -> None:
    """Checks that `raw` is a list of names, each of `known`."""
    if not isinstance(raw, list) or not all(isinstance(x, str) for x in raw):
        raise InputError(f"{name}: expected a list of parameter names", source)
    for param in raw:
        if param not in known:
            raise InputError(f"{name}: {unknown} '{param}' (one of: {', '.join(known)})", source)
