"""A scenario table as TOML text: what `flowtrack generate`, `falsify` and `shrink` write (read back
by :func:`flowtrack.sim.scenario.loader.load_scenario` to the same table)."""

from __future__ import annotations

import json

from flowtrack.sim.scenario.overrides import format_value


def _toml_value(value) -> str:
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return format_value(value)


def to_toml(raw: dict) -> str:
    """A scenario table as TOML text (scalars first, then tables, then arrays of tables)."""
    lines: list[str] = []

    def table(prefix: str, t: dict) -> None:
        for k, v in t.items():
            if not isinstance(v, (dict, list)) or (isinstance(v, list) and not (v and isinstance(v[0], dict))):
                lines.append(f"{k} = {_toml_value(v)}")
        for k, v in t.items():
            if isinstance(v, dict):
                lines.append(f"\n[{prefix}{k}]")
                table(f"{prefix}{k}.", v)
        for k, v in t.items():
            if isinstance(v, list) and v and isinstance(v[0], dict):
                for item in v:
                    lines.append(f"\n[[{prefix}{k}]]")
                    table(f"{prefix}{k}.", item)

    table("", raw)
    return "\n".join(lines) + "\n"
