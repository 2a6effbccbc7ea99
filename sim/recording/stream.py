"""What a recording is made of before it is saved: the entity writer that counts rows, the
simulated-time column, and planned paths as one Arrow column."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import rerun as rr

from flowtrack.sim.recording.layout import TIMELINE

# The drawings are part of this module's interface (tests and callers use recording.obstacle_archetype).


def durations(time_s) -> np.ndarray:
    """Seconds as nanosecond ``timedelta64``, rounded: Rerun truncates float seconds (2.05 s
    would be stored as 2.049999999 s)."""
    return np.round(np.asarray(time_s, dtype=float) * 1e9).astype(np.int64).astype("timedelta64[ns]")


def duration(time_s: float) -> np.timedelta64:
    """One time as :func:`durations` gives it, a scalar (``RecordingStream.set_time`` takes one)."""
    (d,) = durations([time_s])
    return d


class Writer:
    """Accumulates what goes into one recording, then sends it (counts rows per entity)."""

    def __init__(self, rec: rr.RecordingStream):
        self.rec = rec
        self.rows: dict[str, int] = {}

    def static(self, entity: str, archetype) -> None:
        self.rec.log(entity, archetype, static=True)
        self.rows[entity] = self.rows.get(entity, 0) + 1

    def columns(self, entity: str, time_s: np.ndarray, columns) -> None:
        time_s = np.asarray(time_s, dtype=float)
        if time_s.size == 0:
            return
        self.rec.send_columns(entity, indexes=[rr.TimeColumn(TIMELINE, duration=durations(time_s))], columns=columns)
        self.rows[entity] = self.rows.get(entity, 0) + int(time_s.size)

    def scalars(
        self, entity: str, time_s: np.ndarray, values: np.ndarray, name: str, color, width: float = 1.5
    ) -> None:
        values = np.asarray(values, dtype=float)
        keep = np.isfinite(values)
        if not keep.any():
            return
        self.static(entity, rr.SeriesLines(names=[name], colors=[color], widths=[width]))
        self.columns(entity, np.asarray(time_s)[keep], rr.Scalars.columns(scalars=values[keep]))


def strips_column(paths: list, time_s: np.ndarray) -> tuple[np.ndarray, object]:
    """One LineStrips3D row per cycle (an empty row where the path has fewer than 2 points).

    The Arrow array is built here in one piece: Rerun's own conversion goes strip by strip and
    took 0.5 s for the 12 k strips of a 600 s run.
    """
    strips = [np.asarray(p, dtype=np.float32).reshape(-1, 3) for p in paths]
    kept = [s for s in strips if len(s) >= 2]
    if not kept:
        return np.zeros(0), None
    lengths = np.array([1 if len(s) >= 2 else 0 for s in strips], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum([len(s) for s in kept])]).astype(np.int32)
    flat = pa.array(np.concatenate(kept).reshape(-1), type=pa.float32())
    dtype = rr.components.LineStrip3DBatch._ARROW_DATATYPE
    points = pa.FixedSizeListArray.from_arrays(flat, type=dtype.value_type)
    array = pa.ListArray.from_arrays(pa.array(offsets, type=pa.int32()), points, type=dtype)
    return np.asarray(time_s, dtype=float), rr.LineStrips3D.columns(strips=array).partition(lengths)
