"""The table of ``[planner]`` keys in docs/scenario-format.md, generated from the configuration's
metadata (:mod:`flowtrack.planner.config`): a key's row changes only by changing the code.

``flowtrack config`` prints it, ``flowtrack config --write docs/scenario-format.md`` replaces the
table between the file's markers, ``--check`` exits 1 when they differ (flowtrack.sim.tools.config_cli);
tests/planner/test_config.py runs the check.
"""

from __future__ import annotations

from flowtrack.planner.config import BLOCKS, PLANNER_KEYS, key_fields
from flowtrack.planner.config_keys import Key, KeyField
from flowtrack.planner.registry import DEFAULT_KIND, ENTRY_POINT_GROUP, builtin_kinds, resolve

BEGIN = (
    "<!-- planner-keys: generated from planner/config.py by "
    "`flowtrack config --write docs/scenario-format.md`; do not edit by hand -->"
)
END = "<!-- /planner-keys -->"


def number_text(x: float | int) -> str:
    """A number as the docs write it: ``0.01``, ``10``, ``1e6`` (no ``+`` or leading zero in an exponent)."""
    if isinstance(x, float) and x.is_integer() and abs(x) < 1e5:
        return str(int(x))
    text = f"{x:g}"
    if "e" in text:
        mantissa, exponent = text.split("e")
        text = f"{mantissa}e{int(exponent)}"
    return text


def type_text(k: Key) -> str:
    if k.kind != "choice":
        return k.kind
    if k.choices is None:
        raise ValueError(f"key {k.name}: a choice without its Enum of choices")
    names = [f'`"{m.value}"`' for m in k.choices]
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " or " + names[-1]


def range_text(k: Key) -> str:
    """``[0.01, 1e6]``, ``(0, 100]``, with the rules the bounds cannot say; "" for a choice or a boolean."""
    parts = []
    if k.kind in ("number", "integer"):
        low = f"({number_text(k.gt)}" if k.gt is not None else f"[{number_text(k.ge)}" if k.ge is not None else "(-∞"
        high = f"{number_text(k.lt)})" if k.lt is not None else f"{number_text(k.le)}]" if k.le is not None else "∞)"
        parts.append(f"`{low}, {high}`")
    if k.at_least:
        parts.append(f"`≥ {k.at_least}`")
    if k.note:
        parts.append(k.note)
    return ", ".join(parts)


def default_text(kf: KeyField) -> str:
    value = kf.toml_default()
    if value is None:
        return "required"
    if kf.key.kind == "choice":
        return f'`"{value.value}"`'
    if kf.key.kind == "boolean":
        return "`true`" if value else "`false`"
    return f"`{number_text(value)}`"


def _row(name: str, path: str, kf: KeyField) -> str:
    k = kf.key
    return f"| `{name}` | `{path}` | {type_text(k)} | {k.unit} | {default_text(kf)} | {range_text(k)} | {k.doc} |"


HEADER = ["| key | block.field | type | unit | default | range | meaning |", "|---|---|---|---|---|---|---|"]


def table() -> str:
    """The Markdown table of every ``[planner]`` key (``kind``, then the blocks in order), the
    fields set elsewhere, and the keys of the other planner kinds flowtrack ships."""
    shipped = builtin_kinds()
    lines = list(HEADER)
    kinds = ", ".join(f'`"{k}"`' for k in shipped)
    lines.append(
        f'| `kind` | – | string | – | `"{DEFAULT_KIND}"` | {kinds}, an installed `{ENTRY_POINT_GROUP}` '
        f'entry point, or `"package.module:Class"` | which planner flies; the keys below are '
        f"`{DEFAULT_KIND}`'s, another kind may add its own (`flowtrack planners --show KIND`) |"
    )
    lines += [_row(name, kf.path, kf) for name, kf in PLANNER_KEYS.items()]
    lines.append("")
    for kf in key_fields():
        if kf.key.name is None:
            lines.append(
                f"`{kf.path}` is not a `[planner]` key: it is `{kf.key.source}` ({kf.key.unit}; {kf.key.doc})."
            )
    lines.append(
        f"In the code the keys are fields of `PlannerConfig`'s blocks "
        f"({', '.join(f'`{b}`' for b in BLOCKS)}): `config.avoidance.rho0`."
    )
    for kind in shipped:
        own = resolve(kind).keys
        if kind == DEFAULT_KIND or not own:
            continue
        lines += [
            "",
            f'The own keys of `kind = "{kind}"` (`{shipped[kind]}`; it reads the keys above too):',
            "",
            *HEADER,
        ]
        lines += [_row(name, f"options.{kf.field}", kf) for name, kf in own.items()]
    return "\n".join(lines)


def replace_table(text: str, new_table: str) -> str:
    """``text`` with what lies between :data:`BEGIN` and :data:`END` replaced by ``new_table``."""
    start, end = text.find(BEGIN), text.find(END)
    if start < 0 or end < start:
        raise ValueError(f"no planner-key markers ({BEGIN!r} ... {END!r})")
    return text[: start + len(BEGIN)] + "\n" + new_table + "\n" + text[end:]


def first_difference(a: str, b: str) -> str | None:
    """The first line where ``a`` and ``b`` differ, as ``line N: '...'``, or None."""
    la, lb = a.splitlines(), b.splitlines()
    for i in range(max(len(la), len(lb))):
        x = la[i] if i < len(la) else "(end of file)"
        y = lb[i] if i < len(lb) else "(end of file)"
        if x != y:
            return f"line {i + 1}: {x!r}, the code gives {y!r}"
    return None
