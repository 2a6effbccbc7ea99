"""The run progress bar: drawn on a terminal up to the run's duration, absent on a pipe."""

import io
import re

from flowtrack.sim.run.progress import run_progress


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_bar_on_a_terminal_reaches_the_duration():
    out = _Terminal()
    with run_progress(120.0, "demo [aerosonde]", stream=out) as progress:
        for t in (10.0, 20.0, 60.0):
            progress(t)
    text = out.getvalue()
    assert "demo [aerosonde]" in text and "0/120 sim s" in text
    # The bar ends full, with nothing left to go; the elapsed time is the machine's business.
    assert re.search(r"120/120 sim s \[\d+:\d\d<00:00\]$", text.rstrip()), text


def test_nothing_on_a_pipe():
    out = io.StringIO()
    with run_progress(120.0, "demo", stream=out) as progress:
        assert progress is None
    assert out.getvalue() == ""
