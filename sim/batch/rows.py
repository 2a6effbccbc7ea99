"""The results file of a batch: its columns, how a cell is written, and how rows are read back."""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

RESULTS_FILE = "results.csv"
MANIFEST_FILE = "batch.json"
ERRORS_DIR = "errors"

#: Metric columns, in the order of the contract (sim.results.Metrics).
METRIC_COLUMNS: tuple[str, ...] = (
    "collisions",
    "min_clearance_m",
    "min_clearance_by_obstacle_m",
    "standoff_error_rms_m",
    "standoff_error_max_m",
    "height_error_rms_m",
    "settle_time_s",
    "path_length_m",
    "target_estimate_rmse_m",
    "planner_ms_mean",
    "planner_ms_max",
    "sim_time_s",
    "wall_time_s",
    "real_time_factor",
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

def result_columns(grid_keys: Sequence[str]) -> tuple[str, ...]:
    """The header of results.csv for a batch with these grid keys (documented in docs/batch.md)."""
    return (
        ("index", "run_id", "scenario", "scenario_path", "seed_index", "seed", "model")
        + tuple(f"grid.{k}" for k in grid_keys)
        + ("overrides", "termination", "termination_message", "error", "passed")
        + METRIC_COLUMNS
        + tuple(f"expect.{k}" for k in EXPECT_KEYS)
        + ("expect_failed", "run_wall_s", "worker_rss_mb")
    )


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


def read_rows(path: Path) -> list[dict[str, str]]:
    """Rows of a results.csv; a torn last line (a batch killed mid-write) is dropped."""
    if not path.exists():
        return []
    text = path.read_text(encoding="utf-8")
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    return list(csv.DictReader(text.splitlines(keepends=True)))


def _repair_tail(path: Path) -> None:
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        with open(path, "r+b") as fh:
            fh.truncate(data.rfind(b"\n") + 1)


def _write_sorted(path: Path, columns: Sequence[str], rows: list[dict[str, str]]) -> None:
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(columns), extrasaction="ignore", lineterminator="\n")
        writer.writeheader()
        writer.writerows(sorted(rows, key=lambda r: int(r["index"])))
    os.replace(tmp, path)
