"""The results file of a batch: its columns, the typed row, and how a row is written and read back.

One run of a batch is one :class:`ResultRow`.  :meth:`ResultRow.to_cells` writes it as the text
cells of ``results.csv`` and :meth:`ResultRow.from_cells` reads such cells back; they are the only
place where a cell is formatted or parsed, so the report, the ablation, the summary and
``flowtrack compare`` see real types (``int``, ``float | None``, :class:`Termination`, ...).
Writing a row read from a file gives the same text back, so a batch written by an earlier version
resumes and its file is rewritten byte for byte (a file from before the ``planner`` column keeps
its columns: :data:`OPTIONAL_COLUMNS`).
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flowtrack.sim.batch.cells import CellParser, ResultsError
from flowtrack.sim.run.results import Termination

RESULTS_FILE = "results.csv"
MANIFEST_FILE = "batch.json"
ERRORS_DIR = "errors"

#: Metric columns, in the order of the contract (sim.results.Metrics), but the settled standoff
#: RMS (the contract's last metric) beside the settle time it is measured from.
METRIC_COLUMNS: tuple[str, ...] = (
    "collisions",
    "min_clearance_m",
    "min_clearance_by_obstacle_m",
    "standoff_error_rms_m",
    "standoff_error_max_m",
    "height_error_rms_m",
    "settle_time_s",
    "standoff_error_rms_settled_m",
    "path_length_m",
    "target_estimate_rmse_m",
    "planner_ms_mean",
    "planner_ms_max",
    "sim_time_s",
    "wall_time_s",
    "real_time_factor",
)

#: The scalar metrics that are floats (all metric columns but ``collisions`` and the per-obstacle map).
FLOAT_METRICS: tuple[str, ...] = tuple(
    m for m in METRIC_COLUMNS if m not in ("collisions", "min_clearance_by_obstacle_m")
)

#: The ``[expect]`` bounds of the contract; each gets an ``expect.<key>`` column (pass/fail/empty).
EXPECT_KEYS: tuple[str, ...] = (
    "collisions",
    "min_clearance_m",
    "standoff_error_rms_m",
    "standoff_error_max_m",
    "height_error_rms_m",
)

#: Columns measured with a clock or the OS: they differ between two runs of the same batch.
NONDETERMINISTIC_COLUMNS: frozenset[str] = frozenset(
    {"wall_time_s", "real_time_factor", "planner_ms_mean", "planner_ms_max", "run_wall_s", "worker_rss_mb"}
)

#: Decimals of the two worker columns (a clock and the OS counter: more digits would be noise).
RUN_WALL_DECIMALS = 3
WORKER_RSS_DECIMALS = 1


#: Columns a results file written by an earlier version lacks; such a file is resumed and
#: rewritten in its own columns (its rows read back with ``planner = None``).
OPTIONAL_COLUMNS: frozenset[str] = frozenset({"planner"})


def result_columns(grid_keys: Sequence[str]) -> tuple[str, ...]:
    """The header of results.csv for a batch with these grid keys (documented in docs/batch.md)."""
    return (
        ("index", "run_id", "scenario", "scenario_path", "seed_index", "seed", "model", "planner")
        + tuple(f"grid.{k}" for k in grid_keys)
        + ("overrides", "termination", "termination_message", "error", "passed")
        + METRIC_COLUMNS
        + tuple(f"expect.{k}" for k in EXPECT_KEYS)
        + ("expect_failed", "run_wall_s", "worker_rss_mb")
    )


#: The columns every results.csv has, whatever its grid keys and version.
_FIXED_COLUMNS = tuple(c for c in result_columns(()) if c not in OPTIONAL_COLUMNS)


def legacy_columns(columns: Sequence[str]) -> tuple[str, ...]:
    """``columns`` as a results file of an earlier version has them (without :data:`OPTIONAL_COLUMNS`)."""
    return tuple(c for c in columns if c not in OPTIONAL_COLUMNS)


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, dict):
        return json.dumps(value, sort_keys=True)
    return str(value)


@dataclass(frozen=True, slots=True)
class ResultRow:
    """One run of a batch: one row of results.csv, with real types.

    Metrics are None when the run reported none (a null metric, or every metric of a run that
    raised).  ``grid`` holds this run's grid values as TOML literal text, in the batch's grid-key
    order; ``overrides`` every override of the run (``--set`` and grid values).  ``expect`` maps
    each contract bound the scenario sets (of :data:`EXPECT_KEYS`) to whether the run met it;
    ``expect_failed`` lists every failed bound.  ``run_wall_s`` and ``worker_rss_mb`` are rounded
    to the digits the file keeps.  ``planner`` is the planner kind flown (``[planner] kind`` after
    the overrides), None for a row of a file written before that column existed.
    """

    index: int
    run_id: str
    scenario: str
    scenario_path: str
    seed_index: int
    seed: int
    model: str
    termination: Termination
    passed: bool
    planner: str | None = None
    grid: tuple[tuple[str, str], ...] = ()
    overrides: dict[str, Any] = field(default_factory=dict)
    termination_message: str = ""
    error: str = ""
    collisions: int | None = None
    min_clearance_m: float | None = None
    min_clearance_by_obstacle_m: dict[str, float] | None = None
    standoff_error_rms_m: float | None = None
    standoff_error_max_m: float | None = None
    height_error_rms_m: float | None = None
    settle_time_s: float | None = None
    standoff_error_rms_settled_m: float | None = None
    path_length_m: float | None = None
    target_estimate_rmse_m: float | None = None
    planner_ms_mean: float | None = None
    planner_ms_max: float | None = None
    sim_time_s: float | None = None
    wall_time_s: float | None = None
    real_time_factor: float | None = None
    expect: dict[str, bool] = field(default_factory=dict)
    expect_failed: tuple[str, ...] = ()
    run_wall_s: float | None = None
    worker_rss_mb: float | None = None

    # ------------------------------------------------------------------------------------------
    @property
    def completed(self) -> bool:
        """The run flew to its end (not aborted, not raised)."""
        return self.termination is Termination.COMPLETED

    @property
    def planner_label(self) -> str:
        """The planner kind for tables: ``?`` for a row of a file from before the planner column."""
        return self.planner if self.planner is not None else "?"

    @property
    def grid_keys(self) -> tuple[str, ...]:
        return tuple(k for k, _ in self.grid)

    def grid_value(self, key: str) -> str:
        """This run's value of grid key ``key`` (TOML literal text); KeyError if it is no grid key."""
        for k, v in self.grid:
            if k == key:
                return v
        raise KeyError(key)

    def value(self, name: str) -> float:
        """Scalar metric ``name`` as a float, NaN when the run has no value for it."""
        if name not in METRIC_COLUMNS or name == "min_clearance_by_obstacle_m":
            raise KeyError(f"{name!r} is not a scalar metric column")
        v = getattr(self, name)
        return math.nan if v is None else float(v)

    # ------------------------------------------------------------------------------------------
    def to_cells(self) -> dict[str, str]:
        """The cells of this row, keyed and ordered by :func:`result_columns` of its grid keys."""
        cells: dict[str, str] = {
            "index": str(self.index),
            "run_id": self.run_id,
            "scenario": self.scenario,
            "scenario_path": self.scenario_path,
            "seed_index": str(self.seed_index),
            "seed": str(self.seed),
            "model": self.model,
        }
        if self.planner is not None:
            cells["planner"] = self.planner
        for key, text in self.grid:
            cells[f"grid.{key}"] = text
        cells["overrides"] = json.dumps(self.overrides, sort_keys=True)
        cells["termination"] = self.termination.value
        cells["termination_message"] = self.termination_message
        cells["error"] = self.error
        cells["passed"] = _cell(self.passed)
        cells["collisions"] = _cell(self.collisions)
        for name in METRIC_COLUMNS[1:]:
            cells[name] = _cell(getattr(self, name))
        for key in EXPECT_KEYS:
            ok = self.expect.get(key)
            cells[f"expect.{key}"] = "" if ok is None else ("pass" if ok else "fail")
        cells["expect_failed"] = ";".join(self.expect_failed)
        cells["run_wall_s"] = "" if self.run_wall_s is None else f"{self.run_wall_s:.{RUN_WALL_DECIMALS}f}"
        cells["worker_rss_mb"] = "" if self.worker_rss_mb is None else f"{self.worker_rss_mb:.{WORKER_RSS_DECIMALS}f}"
        return cells

    @classmethod
    def from_cells(
        cls, cells: Mapping[str, str | None], source: str | os.PathLike = "results.csv", line: int | None = None
    ) -> ResultRow:
        """Parse one row of results.csv (a ``csv.DictReader`` row).

        Raises :class:`ResultsError` naming ``source``, the row (``line``: its line in the file)
        and the column when a cell is missing or cannot be read as its type.
        """
        p = CellParser(cells, source, line)
        for name in _FIXED_COLUMNS:  # the first missing column in file order, not in parse order
            p.text(name)
        grid = tuple((c[len("grid.") :], p.text(c)) for c in cells if c is not None and c.startswith("grid."))
        expect: dict[str, bool] = {}
        for key in EXPECT_KEYS:
            ok = p.choice(f"expect.{key}", {"pass": True, "fail": False, "": None})
            if ok is not None:
                expect[key] = ok
        return cls(
            index=p.integer("index"),
            run_id=p.text("run_id"),
            scenario=p.text("scenario"),
            scenario_path=p.text("scenario_path"),
            seed_index=p.integer("seed_index"),
            seed=p.integer("seed"),
            model=p.text("model"),
            planner=cells.get("planner"),
            grid=grid,
            overrides=p.overrides("overrides"),
            termination=p.termination("termination"),
            termination_message=p.text("termination_message"),
            error=p.text("error"),
            passed=p.choice("passed", {"true": True, "false": False}),
            collisions=p.integer("collisions", optional=True),
            min_clearance_by_obstacle_m=p.json_object("min_clearance_by_obstacle_m", required=False),
            **{name: p.number(name) for name in FLOAT_METRICS},
            expect=expect,
            expect_failed=p.key_list("expect_failed", EXPECT_KEYS),
            run_wall_s=p.number("run_wall_s"),
            worker_rss_mb=p.number("worker_rss_mb"),
        )


def column(rows: Iterable[ResultRow], name: str) -> np.ndarray:
    """Scalar metric ``name`` of every row as floats (NaN where a row has no value), shape (len(rows),)."""
    return np.array([r.value(name) for r in rows], dtype=float)


def read_rows(path: str | os.PathLike) -> list[ResultRow]:
    """Rows of a results.csv; a torn last line (a batch killed mid-write) is dropped.

    A missing file gives no rows; a corrupt cell raises :class:`ResultsError` naming the file, the
    line and the column.
    """
    path = Path(path)
    if not path.exists():
        return []
    if path.is_dir():
        raise ResultsError(f"{path}: is a folder, not a results file")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ResultsError(f"{path}: cannot read: {exc.strerror or exc}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise ResultsError(f"{path}: line {line}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    reader = csv.DictReader(text.splitlines(keepends=True))
    rows = []
    for cells in reader:
        if None in cells:
            raise ResultsError(
                f"{path}: line {reader.line_num}: {len(cells[None])} more cells than the header has columns"
            )
        rows.append(ResultRow.from_cells(cells, source=path, line=reader.line_num))
    return rows


@dataclass(frozen=True, slots=True)
class ScannedResults:
    """What :func:`scan_results` found in a results.csv: its header (None when it has none or
    an unreadable one), the rows that read back exactly (each with its line of text), and the
    lines it dropped, each with its number and why."""

    header: tuple[str, ...] | None
    rows: tuple[tuple[str, ResultRow], ...]
    dropped: tuple[tuple[int, str], ...]


def scan_results(path: str | os.PathLike) -> ScannedResults:
    """Read a results.csv line by line for a resume, keeping only rows that can be trusted.

    A row is kept when its line is complete (ends in a newline), is UTF-8, has one cell per
    column, parses (:meth:`ResultRow.from_cells`) and writes back to exactly the same cells
    (:meth:`ResultRow.to_cells`): a line torn inside a number (``12`` of ``123.4``), a garbage
    cell or a row short of cells fails one of these and is dropped, so its run is flown again.
    Every row of results.csv is one line (the writer keeps every cell on one line).
    """
    path = Path(path)
    data = path.read_bytes()
    lines = data.split(b"\n")
    tail = lines.pop()  # after the last newline: b"" for a complete file, else a torn line
    dropped: list[tuple[int, str]] = []
    if tail:
        dropped.append((len(lines) + 1, "torn (no newline at its end)"))
    if not lines:
        return ScannedResults(None, (), tuple(dropped))
    try:
        header = tuple(next(csv.reader([lines[0].decode("utf-8")])))
    except (UnicodeDecodeError, StopIteration, csv.Error):
        return ScannedResults(None, (), tuple(dropped))
    kept: list[tuple[str, ResultRow]] = []
    for number, raw in enumerate(lines[1:], start=2):
        try:
            line = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            dropped.append((number, f"not UTF-8 ({exc.reason})"))
            continue
        try:
            cells = next(csv.reader([line]), [])
        except csv.Error as exc:
            dropped.append((number, f"not CSV ({exc})"))
            continue
        if len(cells) != len(header):
            dropped.append((number, f"{len(cells)} cells, the header has {len(header)}"))
            continue
        named = dict(zip(header, cells))
        try:
            row = ResultRow.from_cells(named, source=path, line=number)
        except ResultsError as exc:
            dropped.append((number, str(exc).split(": ", 1)[-1]))
            continue
        if row.to_cells() != named:
            dropped.append((number, "does not read back as written (a torn or edited row)"))
            continue
        kept.append((line, row))
    return ScannedResults(header, tuple(kept), tuple(dropped))


def write_lines(path: Path, header: Sequence[str], lines: Iterable[str]) -> None:
    """Rewrite ``path`` atomically with ``header`` and these row lines (each without its newline)."""
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        csv.writer(fh, lineterminator="\n").writerow(header)
        for line in lines:
            fh.write(line + "\n")
    os.replace(tmp, path)


def _repair_tail(path: Path) -> None:
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        with open(path, "r+b") as fh:
            fh.truncate(data.rfind(b"\n") + 1)


def write_sorted(path: Path, columns: Sequence[str], rows: Iterable[ResultRow]) -> None:
    """Rewrite ``path`` atomically with ``rows`` in index order, in ``columns`` (a cell of a
    column the file does not have, an optional one, is left out)."""
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(columns), lineterminator="\n", extrasaction="ignore")
        writer.writeheader()
        writer.writerows(r.to_cells() for r in sorted(rows, key=lambda r: r.index))
    os.replace(tmp, path)
