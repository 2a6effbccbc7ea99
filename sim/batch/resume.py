"""What a batch keeps between runs of `flowtrack batch`: its manifest (the plan it was started with,
read and written atomically) and, on `--resume`, the finished rows of results.csv that can be
trusted (the rest fly again, and the file is repaired)."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from flowtrack.sim.batch import worker
from flowtrack.sim.batch.plan import BatchError, BatchPlan
from flowtrack.sim.batch.rows import (
    ResultRow,
    legacy_columns,
    scan_results,
    write_lines,
)


def read_manifest(path: Path) -> dict:
    try:
        value = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise BatchError(
            f"{path}: not a batch manifest (not JSON: {worker.one_line(str(exc))}); cannot resume"
        ) from None
    if not isinstance(value, dict):
        raise BatchError(f"{path}: not a batch manifest (a JSON {type(value).__name__}, not an object); cannot resume")
    return value


def write_manifest(path: Path, manifest: dict) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def resume_rows(results: Path, columns: tuple[str, ...], plan: BatchPlan) -> tuple[tuple[str, ...], list[ResultRow]]:
    """The columns to keep writing ``results`` in, and its finished runs that can be trusted;
    repairs the file (atomically) when it drops anything, and says so on stderr.  A file of an
    earlier version lacks the optional columns: it keeps its own, and is rewritten byte for byte."""
    scanned = scan_results(results)
    if scanned.header is None:
        if b"\n" in results.read_bytes():
            raise BatchError(f"{results}: its header is not readable (not UTF-8 CSV); cannot resume")
        write_lines(results, columns, ())  # killed while writing the header: start the file again
        return columns, []
    if scanned.header not in (columns, legacy_columns(columns)):
        raise BatchError(f"{results}: columns differ from this batch's; cannot resume")
    columns = scanned.header
    by_id = {s.run_id: s for s in plan.specs}
    kept: list[tuple[str, ResultRow]] = []
    dropped = list(scanned.dropped)
    seen: set[str] = set()
    for line, r in scanned.rows:
        spec = by_id.get(r.run_id)
        if spec is None:
            dropped.append((-1, f"run {r.run_id!r} is not in this batch"))
        elif r.run_id in seen:
            dropped.append((-1, f"run {r.run_id!r} is there twice"))
        elif (r.index, r.seed, r.seed_index, r.scenario_path) != (
            spec.index,
            spec.seed,
            spec.seed_index,
            spec.scenario_path,
        ):
            dropped.append((-1, f"run {r.run_id!r} has index/seed/path cells that are not this batch's"))
        else:
            seen.add(r.run_id)
            kept.append((line, r))
    if dropped:
        where = "; ".join((f"line {n}: " if n > 0 else "") + why for n, why in dropped[:5])
        more = f" (and {len(dropped) - 5} more)" if len(dropped) > 5 else ""
        print(
            f"flowtrack batch: warning: {results}: dropped {len(dropped)} row(s) that cannot be trusted, "
            f"their runs fly again: {where}{more}",
            file=sys.stderr,
        )
        write_lines(results, columns, (line for line, _ in kept))
    return columns, [r for _, r in kept]
