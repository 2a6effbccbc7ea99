"""Validating a parsed TOML document key by key (shared by the scenario and aircraft-data loaders).

A :class:`TomlTable` wraps one table of the document.  Each accessor reads one key, checks its
type and range, and records the key as known; :meth:`TomlTable.done` then refuses every key the
loader never asked for, with the closest known name as a suggestion, so a typo (``kI`` for
``ki``) is an error instead of a silently missing value.  Every failure raises the subclass's
:attr:`TomlTable.error` with one line: ``<file>: <dotted.key>: <problem>``.

This module does not read or parse files (``tomllib`` stays with the loaders that own a schema).
"""

from __future__ import annotations

import difflib
import json
import math
import re
from enum import Enum
from pathlib import Path
from typing import Any, ClassVar, Literal, NoReturn, Self, TypedDict, TypeVar, Unpack, overload

Vec3 = tuple[float, float, float]
E = TypeVar("E", bound=Enum)


class Bounds(TypedDict, total=False):
    """The range keywords of :meth:`TomlTable.number` (each None: no bound)."""

    gt: float | None
    ge: float | None
    lt: float | None
    le: float | None


#: How alike an unknown key and a known one must be (difflib ratio, case-folded) to be suggested.
SUGGESTION_CUTOFF = 0.6


def is_number(value: Any) -> bool:
    """An int or float that is not a bool (TOML booleans are Python ints)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def type_name(value: Any) -> str:
    """The TOML kind of ``value`` with its article, for messages ("an integer", "a table")."""
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, dict):
        return "a table"
    return type(value).__name__


def describe(value: Any) -> str:
    """Like :func:`type_name`, with the length of an array."""
    if isinstance(value, list):
        return f"an array of {len(value)}"
    return type_name(value)


def closest(name: str, known: list[str]) -> str | None:
    """The known key most like ``name`` (ignoring case), or None if none is close enough."""
    folded = {k.casefold(): k for k in sorted(known)}
    match = difflib.get_close_matches(name.casefold(), list(folded), n=1, cutoff=SUGGESTION_CUTOFF)
    return folded[match[0]] if match else None


#: A TOML bare key; any other key name is shown quoted (``" "``, ``"a.b"``).
BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


class TomlTable:
    """One TOML table being validated; remembers which keys were asked for.

    Subclasses set :attr:`error` to the exception class their loader raises (it is called with
    the one-line message).  ``path`` is the dotted key path of this table ("" at the top level).
    """

    error: ClassVar[type[Exception]] = ValueError

    def __init__(self, file: Path, path: str, raw: Any):
        self.file = file
        self.path = path
        if not isinstance(raw, dict):
            self.fail(path, f"must be a table, got {type_name(raw)}")
        self.raw = raw
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        """The dotted path of key ``name`` as TOML writes it: a name that is not a bare key (blank,
        a dot, a space, any character outside ``A-Za-z0-9_-``) is quoted, so it can be seen."""
        shown = name if BARE_KEY.fullmatch(name) else json.dumps(name)
        return f"{self.path}.{shown}" if self.path else shown

    def fail(self, key_path: str, problem: str) -> NoReturn:
        raise type(self).error(f"{self.file}: {key_path or '(top level)'}: {problem}")

    def has(self, name: str) -> bool:
        return name in self.raw

    def _get(self, name: str, required: bool) -> Any:
        self.used.add(name)
        if name not in self.raw:
            if required:
                self.fail(self.key(name), "required key is missing")
            return None
        return self.raw[name]

    @overload
    def number(
        self, name: str, *, required: Literal[True], default: float | None = None, **bounds: Unpack[Bounds]
    ) -> float: ...
    @overload
    def number(self, name: str, *, required: bool = False, default: float, **bounds: Unpack[Bounds]) -> float: ...
    @overload
    def number(
        self, name: str, *, required: bool = False, default: None = None, **bounds: Unpack[Bounds]
    ) -> float | None: ...
    def number(
        self,
        name: str,
        *,
        required: bool = False,
        default: float | None = None,
        gt: float | None = None,
        ge: float | None = None,
        lt: float | None = None,
        le: float | None = None,
    ) -> float | None:
        value = self._get(name, required)
        if value is None:
            return default
        return self.check_number(self.key(name), value, gt=gt, ge=ge, lt=lt, le=le)

    def check_number(
        self,
        key_path: str,
        value: Any,
        *,
        gt: float | None = None,
        ge: float | None = None,
        lt: float | None = None,
        le: float | None = None,
    ) -> float:
        if not is_number(value):
            self.fail(key_path, f"must be a number, got {type_name(value)}")
        value = float(value)
        if not math.isfinite(value):
            self.fail(key_path, f"must be finite, got {value}")
        if gt is not None and not value > gt:
            self.fail(key_path, f"must be > {gt:g}, got {value:g}")
        if ge is not None and not value >= ge:
            self.fail(key_path, f"must be >= {ge:g}, got {value:g}")
        if lt is not None and not value < lt:
            self.fail(key_path, f"must be < {lt:g}, got {value:g}")
        if le is not None and not value <= le:
            self.fail(key_path, f"must be <= {le:g}, got {value:g}")
        return value

    @overload
    def integer(
        self,
        name: str,
        *,
        required: Literal[True],
        default: int | None = None,
        ge: float | None = None,
        le: float | None = None,
    ) -> int: ...
    @overload
    def integer(
        self, name: str, *, required: bool = False, default: int, ge: float | None = None, le: float | None = None
    ) -> int: ...
    @overload
    def integer(
        self,
        name: str,
        *,
        required: bool = False,
        default: None = None,
        ge: float | None = None,
        le: float | None = None,
    ) -> int | None: ...
    def integer(
        self,
        name: str,
        *,
        required: bool = False,
        default: int | None = None,
        ge: float | None = None,
        le: float | None = None,
    ) -> int | None:
        """An integer (not a bool) in [ge, le]; the bounds may be floats (a planner key's range)."""
        value = self._get(name, required)
        if value is None:
            return default
        if not isinstance(value, int) or isinstance(value, bool):
            self.fail(self.key(name), f"must be an integer, got {type_name(value)}")
        if ge is not None and value < ge:
            self.fail(self.key(name), f"must be >= {ge}, got {value}")
        if le is not None and value > le:
            self.fail(self.key(name), f"must be <= {le}, got {value}")
        return value

    @overload
    def string(self, name: str, *, required: Literal[True], default: str | None = None) -> str: ...
    @overload
    def string(self, name: str, *, required: bool = False, default: str) -> str: ...
    @overload
    def string(self, name: str, *, required: bool = False, default: None = None) -> str | None: ...
    def string(self, name: str, *, required: bool = False, default: str | None = None) -> str | None:
        value = self._get(name, required)
        if value is None:
            return default
        if not isinstance(value, str):
            self.fail(self.key(name), f"must be a string, got {type_name(value)}")
        return value

    @overload
    def identifier(
        self, name: str, pattern: re.Pattern[str], rule: str, *, required: Literal[True], default: str | None = None
    ) -> str: ...
    @overload
    def identifier(
        self, name: str, pattern: re.Pattern[str], rule: str, *, required: bool = False, default: None = None
    ) -> str | None: ...
    def identifier(
        self, name: str, pattern: "re.Pattern[str]", rule: str, *, required: bool = False, default: str | None = None
    ) -> str | None:
        """A string matching ``pattern`` in full (``rule`` says in words what it allows)."""
        value = self.string(name, required=required, default=default)
        if value is not None:
            self.check_identifier(self.key(name), value, pattern, rule)
        return value

    def check_identifier(self, key_path: str, value: str, pattern: "re.Pattern[str]", rule: str) -> str:
        if not pattern.fullmatch(value):
            self.fail(key_path, f"{json.dumps(value)} is not allowed: {rule}")
        return value

    def boolean(self, name: str, *, default: bool) -> bool:
        value = self._get(name, False)
        if value is None:
            return default
        if not isinstance(value, bool):
            self.fail(self.key(name), f"must be true or false, got {type_name(value)}")
        return value

    @overload
    def choice(self, name: str, enum: type[E], *, default: E | None = None, required: Literal[True]) -> E: ...
    @overload
    def choice(self, name: str, enum: type[E], *, default: E, required: bool = False) -> E: ...
    @overload
    def choice(self, name: str, enum: type[E], *, default: None = None, required: bool = False) -> E | None: ...
    def choice(self, name: str, enum: type[E], *, default: E | None = None, required: bool = False) -> E | None:
        value = self._get(name, required)
        if value is None:
            return default
        allowed = [m.value for m in enum]
        if not isinstance(value, str) or value not in allowed:
            shown = f'"{value}"' if isinstance(value, str) else type_name(value)
            self.fail(self.key(name), f"must be one of {', '.join(repr(a) for a in allowed)}, got {shown}")
        return enum(value)

    @overload
    def vec3(
        self,
        name: str,
        *,
        required: Literal[True],
        default: Vec3 | None = None,
        positive: bool = False,
        limit: float | None = None,
    ) -> Vec3: ...
    @overload
    def vec3(
        self, name: str, *, required: bool = False, default: Vec3, positive: bool = False, limit: float | None = None
    ) -> Vec3: ...
    @overload
    def vec3(
        self,
        name: str,
        *,
        required: bool = False,
        default: None = None,
        positive: bool = False,
        limit: float | None = None,
    ) -> Vec3 | None: ...
    def vec3(
        self,
        name: str,
        *,
        required: bool = False,
        default: Vec3 | None = None,
        positive: bool = False,
        limit: float | None = None,
    ) -> Vec3 | None:
        value = self._get(name, required)
        if value is None:
            return default
        return self.check_vec3(self.key(name), value, positive=positive, limit=limit)

    def check_vec3(self, key_path: str, value: Any, *, positive: bool = False, limit: float | None = None) -> Vec3:
        """Three finite numbers; ``positive``: each > 0; ``limit``: each within [-limit, limit]."""
        if not isinstance(value, list) or len(value) != 3:
            self.fail(key_path, f"must be an array of 3 numbers [x, y, z], got {describe(value)}")
        x, y, z = (
            self.check_number(
                f"{key_path}[{i}]",
                v,
                gt=0.0 if positive else None,
                ge=None if limit is None or positive else -limit,
                le=limit,
            )
            for i, v in enumerate(value)
        )
        return x, y, z

    def vec3_list(self, name: str, *, required: bool = False, limit: float | None = None) -> tuple[Vec3, ...]:
        value = self._get(name, required)
        if value is None:
            return ()
        if not isinstance(value, list) or not value:
            self.fail(self.key(name), f"must be a non-empty array of [x, y, z] points, got {describe(value)}")
        return tuple(self.check_vec3(f"{self.key(name)}[{i}]", v, limit=limit) for i, v in enumerate(value))

    def child(self, path: str, raw: Any) -> Self:
        """A table below this one, validated by the same class (so it raises the same error)."""
        return type(self)(self.file, path, raw)

    @overload
    def table(self, name: str, *, required: Literal[True]) -> Self: ...
    @overload
    def table(self, name: str, *, required: bool = False) -> Self | None: ...
    def table(self, name: str, *, required: bool = False) -> Self | None:
        value = self._get(name, required)
        if value is None:
            return None
        return self.child(self.key(name), value)

    def tables(self, name: str) -> list[Self]:
        value = self._get(name, False)
        if value is None:
            return []
        if not isinstance(value, list):
            self.fail(self.key(name), f"must be an array of tables ([[{self.key(name)}]]), got {type_name(value)}")
        return [self.child(f"{self.key(name)}[{i}]", v) for i, v in enumerate(value)]

    def allow(self, *names: str) -> None:
        """Declare every key this table may hold and refuse any other now.

        Calling it before reading lets a typo be reported as the unknown key it is (``kP``; did
        you mean ``kp``?) rather than as the required key it hides (``kp`` is missing).
        """
        self.used.update(names)
        self.done()

    def done(self, ignore: tuple[str, ...] = ()) -> None:
        """Refuse the first key (in file order) that no accessor asked for."""
        unknown = [k for k in self.raw if k not in self.used and k not in ignore]
        if not unknown:
            return
        name = unknown[0]
        what = "unknown table" if isinstance(self.raw[name], dict) else "unknown key"
        suggestion = closest(name, list(self.used))
        self.fail(self.key(name), f"{what}; did you mean '{suggestion}'?" if suggestion else what)
