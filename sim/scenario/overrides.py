"""The ``KEY=VALUE`` override syntax of ``--set`` and ``--grid``, used by every command.

A key is a dotted path into the scenario table (``planner.rho0``, ``obstacles[2].radius_m``); a
value is a TOML literal, or bare text when it is not one.  :func:`apply_override` sets a parsed
override in a raw scenario table before the loader validates it, so an override obeys the same
rules as the file.
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from pathlib import Path
from typing import Any

from flowtrack.sim.scenario.spec import ScenarioError
from flowtrack.sim.scenario.tomltable import type_name

_KEY_RE = re.compile(r"^[A-Za-z_][\w-]*(\[\d+\])?(\.[A-Za-z_][\w-]*(\[\d+\])?)*$")


class OverrideError(ValueError):
    """A malformed ``--set`` or ``--grid`` argument (no ``=``, a bad key path, no values)."""


def parse_value(text: str) -> Any:
    """Parse a command-line value as a TOML literal, falling back to the raw string.

    ``"1.5"`` -> 1.5, ``"3"`` -> 3, ``"true"`` -> True, ``"[1, 2]"`` -> [1, 2], ``'"ccw"'`` -> "ccw",
    ``"ccw"`` -> "ccw" (not valid TOML, so kept as text).
    """
    stripped = text.strip()
    if "\n" in stripped or "\r" in stripped:
        return text
    try:
        parsed = tomllib.loads(f"v = {stripped}")
    except tomllib.TOMLDecodeError:
        return stripped
    if set(parsed) != {"v"}:
        return stripped
    return parsed["v"]


def _check_key(key: str, text: str) -> str:
    if not _KEY_RE.match(key):
        raise OverrideError(
            f"bad key {key!r} in {text!r}: expected a dotted key path such as planner.rho0 or obstacles[2].radius_m"
        )
    return key


def parse_override(text: str) -> tuple[str, Any]:
    """``"planner.rho0=1.5"`` -> ``("planner.rho0", 1.5)``; the value is parsed by :func:`parse_value`.

    Raises
    ------
    OverrideError
        No ``=``, or a key that is not a dotted key path.
    """
    key, sep, value = text.partition("=")
    if not sep:
        raise OverrideError(f"bad override {text!r}: expected KEY=VALUE")
    return _check_key(key.strip(), text), parse_value(value)


def parse_set_items(items: list[str] | None, defaults: dict | None = None) -> dict:
    """The ``--set KEY=VALUE`` items of a command as an overrides dict (``defaults`` first, the
    items win); a bad item is a ScenarioError naming ``--set``."""
    out = dict(defaults or {})
    for item in items or ():
        try:
            key, value = parse_override(item)
        except OverrideError as exc:
            raise ScenarioError(f"--set: {exc}") from None
        out[key] = value
    return out


def split_top_level(text: str, sep: str = ",") -> list[str]:
    """Split on ``sep`` outside brackets, braces and quotes: ``"[1,2],[3,4]"`` -> ``["[1,2]", "[3,4]"]``."""
    parts, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            if ch == quote:
                quote = ""
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == sep and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    parts.append(text[start:])
    return parts


def parse_grid(text: str) -> tuple[str, tuple[Any, ...]]:
    """``"planner.rho0=0.5,1,2"`` -> ``("planner.rho0", (0.5, 1, 2))``; lists may be values: ``k=[1,2],[3,4]``."""
    key, sep, values = text.partition("=")
    if not sep:
        raise OverrideError(f"bad grid {text!r}: expected KEY=V1,V2,...")
    key = _check_key(key.strip(), text)
    items = [v for v in split_top_level(values) if v.strip()]
    if not items:
        raise OverrideError(f"bad grid {text!r}: no values")
    if key == "seed":
        raise OverrideError("grid over 'seed' is not supported: use --seeds N")
    return key, tuple(parse_value(v) for v in items)


def _toml_string(text: str) -> str:
    # JSON string escapes are TOML basic-string escapes, except that TOML also forbids a raw DEL.
    return json.dumps(text, ensure_ascii=False).replace("\x7f", "\\u007f")


def format_value(value: Any) -> str:
    """Inverse of :func:`parse_value`: a TOML literal (or bare text) that parses back to ``value``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return value if parse_value(value) == value and value == value.strip() and value else _toml_string(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(format_value(v) if not isinstance(v, str) else _toml_string(v) for v in value) + "]"
    if isinstance(value, dict):
        inner = ", ".join(
            f"{k} = {format_value(v) if not isinstance(v, str) else _toml_string(v)}" for k, v in value.items()
        )
        return "{" + inner + "}"
    raise OverrideError(f"cannot format override value {value!r}")


def apply_override(raw: dict, dotted_key: str, value: Any, file: Path) -> None:
    """Set ``dotted_key`` (``planner.rho0``, ``obstacles[2].radius_m``) in the raw table.

    Raises
    ------
    ScenarioError
        A path that does not lead to a table: through a number (``uav.position_m[0].x``), into
        a missing array entry, or with an empty or malformed part.
    """
    node: Any = raw
    walked: list[str] = []
    parts = dotted_key.split(".")
    for depth, part in enumerate(parts):
        index = None
        if part.endswith("]") and "[" in part:
            part, _, idx = part[:-1].partition("[")
            try:
                index = int(idx)
            except ValueError:
                raise ScenarioError(f"{file}: {dotted_key}: bad index [{idx}] in override") from None
        last = depth == len(parts) - 1
        if not part:
            raise ScenarioError(f"{file}: {dotted_key}: empty key in override")
        if not isinstance(node, dict):
            # Only a table has keys: the path went through a number, a string or an array.
            where = ".".join(walked)
            raise ScenarioError(
                f"{file}: {dotted_key}: {where} is {type_name(node)}, not a table, so it has no key {part!r}"
            )
        if index is None:
            if last:
                node[part] = value
                return
            node = node.setdefault(part, {})
            walked.append(part)
        else:
            seq = node.get(part)
            if not isinstance(seq, list) or not -len(seq) <= index < len(seq):
                count = len(seq) if isinstance(seq, list) else 0
                raise ScenarioError(f"{file}: {dotted_key}: {part} has {count} entries, no [{index}]")
            if last:
                seq[index] = value
                return
            node = seq[index]
            walked.append(f"{part}[{index}]")
