"""Reading the typed cells of one results.csv row: every failure names the file, the row and the
column (:meth:`flowtrack.sim.batch.rows.ResultRow.from_cells`)."""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from typing import Any, Literal, overload

from flowtrack.sim.run.results import Termination


class ResultsError(ValueError):
    """A results.csv that cannot be read: the message names the file, the row and the column."""


class CellParser:
    """Reads typed cells of one CSV row; every failure names the file, the row and the column."""

    def __init__(self, cells: Mapping[str, str | None], source: str | os.PathLike, line: int | None) -> None:
        self.cells = cells
        self.source = str(source)
        self.line = line

    def fail(self, column: str, problem: str) -> ResultsError:
        where = f"line {self.line}" if self.line is not None else "row"
        run = self.cells.get("run_id")
        if run and column != "run_id":
            where += f" (run {run})"
        return ResultsError(f"{self.source}: {where}, column {column!r}: {problem}")

    def text(self, column: str) -> str:
        value = self.cells.get(column)
        if value is None:
            # csv.DictReader gives None for a column a short row lacks; a missing header is the same.
            raise self.fail(column, "missing (short row or a results file of another format)")
        return value

    @overload
    def integer(self, column: str, optional: Literal[False] = False) -> int: ...
    @overload
    def integer(self, column: str, optional: bool) -> int | None: ...
    def integer(self, column: str, optional: bool = False) -> int | None:
        """An integer cell; an empty cell is None only when ``optional``."""
        text = self.text(column)
        if text == "" and optional:
            return None
        try:
            return int(text)
        except ValueError:
            raise self.fail(column, f"{text!r} is not an integer") from None

    def number(self, column: str) -> float | None:
        text = self.text(column)
        if text == "":
            return None
        try:
            return float(text)
        except ValueError:
            raise self.fail(column, f"{text!r} is not a number") from None

    def overrides(self, column: str) -> dict:
        """A JSON object of override values: TOML has no null, so none may be null."""
        value = self.json_object(column, required=True)

        def has_null(v: Any) -> bool:
            if isinstance(v, dict):
                return any(has_null(x) for x in v.values())
            if isinstance(v, list):
                return any(has_null(x) for x in v)
            return v is None

        for key, v in value.items():
            if has_null(v):
                raise self.fail(column, f"the value of {key!r} holds a null, which no override can be")
        return value

    def key_list(self, column: str, allowed: Sequence[str]) -> tuple[str, ...]:
        """``;``-separated names, each one of ``allowed`` (empty: none)."""
        keys = tuple(k for k in self.text(column).split(";") if k)
        for k in keys:
            if k not in allowed:
                raise self.fail(column, f"{k!r} is not a bound ({', '.join(allowed)})")
        return keys

    def choice(self, column: str, allowed: Mapping[str, Any]) -> Any:
        text = self.text(column)
        if text not in allowed:
            shown = ", ".join(repr(k) for k in allowed)
            raise self.fail(column, f"{text!r} is not one of {shown}")
        return allowed[text]

    def termination(self, column: str) -> Termination:
        text = self.text(column)
        try:
            return Termination(text)
        except ValueError:
            shown = ", ".join(t.value for t in Termination)
            raise self.fail(column, f"{text!r} is not a termination ({shown})") from None

    @overload
    def json_object(self, column: str, required: Literal[True]) -> dict: ...
    @overload
    def json_object(self, column: str, required: bool) -> dict | None: ...
    def json_object(self, column: str, required: bool) -> dict | None:
        text = self.text(column)
        if text == "" and not required:
            return None
        try:
            value = json.loads(text)
        except json.JSONDecodeError as exc:
            raise self.fail(column, f"not JSON ({exc.msg} at character {exc.pos})") from None
        if not isinstance(value, dict):
            raise self.fail(column, f"expected a JSON object, got {type(value).__name__}")
        return value
