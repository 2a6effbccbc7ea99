"""``candidates.csv`` of a falsification: one row per evaluated candidate, appended and flushed.

A row is written once its run is in; a row that a kill cut short (a last line without its cells)
is dropped when the file is read again, and the run it stood for is taken from its generation's
batch file (``screen/gNNNN/results.csv``, written run by run by the batch engine) or flown again.
Rows are keyed by the candidate id: a candidate is never counted twice.
"""

from __future__ import annotations

import csv
import math
import os
import sys
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path

CANDIDATES_FILE = "candidates.csv"


@dataclass(frozen=True, slots=True)
class CandidateRow:
    """One screened candidate: where it is, how it flew, and its score (lower is worse for the planner)."""

    eval: int
    id: str
    generation: int
    search: str
    file: str
    draws: int  # draws of the family until this fair one (1: the first was fair)
    model: str
    termination: str
    collisions: int | None
    min_clearance_m: float | None
    standoff_error_rms_m: float | None
    score: float

    def to_cells(self) -> dict[str, str]:
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = "" if v is None else (repr(v) if isinstance(v, float) else str(v))
        return out

    @classmethod
    def from_cells(cls, cells: Mapping[str, str]) -> "CandidateRow":
        """One ledger row (every cell present: the reader drops a short row before it gets here)."""

        def opt_float(k: str) -> float | None:
            return None if not cells[k] else float(cells[k])

        score = float(cells["score"])
        if not math.isfinite(score):
            raise ValueError("score is not finite")
        return cls(
            int(cells["eval"]),
            str(cells["id"]),
            int(cells["generation"]),
            str(cells["search"]),
            str(cells["file"]),
            int(cells["draws"]),
            str(cells["model"]),
            str(cells["termination"]),
            None if not cells["collisions"] else int(cells["collisions"]),
            opt_float("min_clearance_m"),
            opt_float("standoff_error_rms_m"),
            score,
        )


COLUMNS = tuple(f.name for f in fields(CandidateRow))


def atomic_write(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename (never half a file)."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


class Ledger:
    """The rows of ``DIR/candidates.csv`` by candidate id; :meth:`append` adds and flushes rows."""

    def __init__(self, out_dir: Path):
        self.path = out_dir / CANDIDATES_FILE
        self.rows: dict[str, CandidateRow] = {}
        if self.path.is_file():
            self._read()
        else:
            self._rewrite()

    def _read(self) -> None:
        dropped = 0
        with open(self.path, newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            if tuple(reader.fieldnames or ()) != COLUMNS:
                raise ValueError(
                    f"{self.path}: columns differ from a falsification's ({', '.join(COLUMNS)}); cannot resume"
                )
            for cells in reader:
                try:
                    if None in cells or any(v is None for v in cells.values()):
                        raise ValueError("a short row")
                    row = CandidateRow.from_cells(cells)
                except (ValueError, TypeError, KeyError):
                    dropped += 1
                    continue
                if row.id in self.rows:
                    dropped += 1
                    continue
                self.rows[row.id] = row
        if dropped:
            print(
                f"flowtrack falsify: warning: {self.path}: dropped {dropped} row(s) cut short or repeated; "
                f"their candidates are taken from their batch files or flown again",
                file=sys.stderr,
            )
            self._rewrite()

    def _rewrite(self) -> None:
        lines = [",".join(COLUMNS)]
        for row in sorted(self.rows.values(), key=lambda r: r.eval):
            lines.append(_csv_line(row))
        atomic_write(self.path, "\n".join(lines) + "\n")

    def __contains__(self, cid: str) -> bool:
        return cid in self.rows

    def __len__(self) -> int:
        return len(self.rows)

    def append(self, rows: list[CandidateRow]) -> None:
        new = [r for r in rows if r.id not in self.rows]
        with open(self.path, "a", encoding="utf-8", newline="") as fh:
            for r in new:
                fh.write(_csv_line(r) + "\n")
                fh.flush()
                self.rows[r.id] = r

    def ranked(self) -> list[CandidateRow]:
        """Every row, worst for the planner (lowest score) first; ties by evaluation order."""
        return sorted(self.rows.values(), key=lambda r: (r.score, r.eval))


def _csv_line(row: CandidateRow) -> str:
    import io

    buf = io.StringIO()
    csv.DictWriter(buf, fieldnames=list(COLUMNS), lineterminator="").writerow(row.to_cells())
    return buf.getvalue()
