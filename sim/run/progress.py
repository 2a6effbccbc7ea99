"""A progress bar for one run on a terminal (simulated time and ETA); nothing on a pipe."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager


@contextmanager
def run_progress(duration_s: float, label: str, stream=None) -> Iterator[Callable[[float], None] | None]:
    """Yield a ``progress(sim_time_s)`` callback drawing a bar on ``stream`` (stderr) when it is a
    terminal, or None (no bar, no cost) when it is not."""
    stream = sys.stderr if stream is None else stream
    if not getattr(stream, "isatty", lambda: False)():
        yield None
        return
    from tqdm import tqdm

    bar = tqdm(
        total=round(float(duration_s), 1),
        unit="sim s",
        desc=label,
        file=stream,
        dynamic_ncols=True,
        bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} sim s [{elapsed}<{remaining}]",
    )
    try:
        yield lambda t: bar.update(round(t - bar.n, 1))
        bar.update(round(bar.total - bar.n, 1))
    finally:
        bar.close()
