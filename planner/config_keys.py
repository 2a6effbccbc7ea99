"""The metadata of one configuration field (:mod:`flowtrack.planner.config`): its ``[planner]``
TOML key, kind, unit, range, default and one-line doc, attached to the dataclass field itself
(``dataclasses.fields(block)[i].metadata["key"]``), so a key is spelled in one place.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, Callable, TypedDict


@dataclass(frozen=True, slots=True)
class Key:
    """What one configuration field is to the scenario file and to its reader.

    ``name`` the ``[planner]`` TOML key (None: not a planner key, set from ``source``);
    ``kind`` "number", "integer", "boolean" or "choice" (of ``choices``); ``unit`` the TOML
    value's unit ("–" none); ``gt``/``ge``/``lt``/``le`` its range in that unit; ``at_least``
    another key this one may not be below; ``note`` a rule the range cannot say;
    ``to_field``/``from_field`` convert a TOML value to the field's unit and back.
    """

    name: str | None
    kind: str
    unit: str
    doc: str
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    choices: type[Enum] | None = None
    required: bool = False
    at_least: str | None = None
    note: str = ""
    source: str = ""
    to_field: Callable[[Any], Any] | None = None
    from_field: Callable[[Any], Any] | None = None


def _kind_of(default: Any) -> tuple[str, type[Enum] | None]:
    if isinstance(default, Enum):
        return "choice", type(default)
    if isinstance(default, bool):
        return "boolean", None
    if isinstance(default, int):
        return "integer", None
    return "number", None


def key(
    name: str | None,
    default: Any = dataclasses.MISSING,
    *,
    unit: str = "–",
    doc: str,
    kind: str | None = None,
    **rules: Any,
) -> Any:
    """A dataclass field whose metadata is its :class:`Key` (``kind`` from the default's type)."""
    found, choices = _kind_of(default) if kind is None else (kind, None)
    spec = Key(name, found, unit, doc, choices=choices, required=default is dataclasses.MISSING, **rules)
    return field(default=default, metadata={"key": spec})


@dataclass(frozen=True, slots=True)
class KeyField:
    """One configuration field: its block's name, its field name, its :class:`Key` and default."""

    block: str
    field: str
    key: Key
    default: Any

    @property
    def path(self) -> str:
        return f"{self.block}.{self.field}"

    def field_value(self, value: Any) -> Any:
        """A TOML value of this key as the field holds it (degrees to radians; a choice's text to
        its Enum)."""
        k = self.key
        if k.choices is not None and not isinstance(value, k.choices):
            value = k.choices(value)
        return k.to_field(value) if k.to_field else value

    def toml_default(self) -> Any:
        """The default in the TOML key's unit (None: required)."""
        if self.default is dataclasses.MISSING:
            return None
        return self.key.from_field(self.default) if self.key.from_field else self.default


# Ranges shared by several keys (the scenario loader's limits, docs/scenario-format.md "Limits":
# beyond them the planner's arithmetic overflows, stalls or exhausts memory).
MIN_LENGTH_M, MAX_LENGTH_M = 0.01, 1e6
MIN_RATE_HZ, MAX_RATE_HZ = 1e-3, 10_000
MIN_STEP_S, MAX_STEP_S = 1e-3, 10.0
MAX_COEFFICIENT = 100.0
MAX_WEIGHT = 1e6
MAX_STEPS = 1000
MAX_COUNT = 1000


class Rules(TypedDict, total=False):
    """Keywords of :func:`key` that several keys share (spread as ``**LENGTH``)."""

    unit: str
    ge: float
    le: float
    to_field: Callable[[Any], Any]
    from_field: Callable[[Any], Any]


DEGREES = Rules(unit="deg", to_field=math.radians, from_field=math.degrees)
LENGTH = Rules(unit="m", ge=MIN_LENGTH_M, le=MAX_LENGTH_M)
WEIGHT = Rules(ge=0.0, le=MAX_WEIGHT)
OPTIMISER_DOC = "used by the receding-horizon optimiser: "
