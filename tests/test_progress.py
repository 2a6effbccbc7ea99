"""The run progress bar: drawn on a terminal up to the run's duration, absent on a pipe."""

import io

from flowtrack.sim.progress import run_progress


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_bar_on_a_terminal_reaches_the_duration():
    out = _Terminal()
    with run_progress(120.0, "demo [aerosonde]", stream=out) as progress:
        for t in (10.0, 20.0, 60.0):
            progress(t)
    text = out.getvalue()
    assert "demo [aerosonde]" in text and "0/120 sim s" in text and text.rstrip().endswith("120/120 sim s [00:00<00:00]")


def test_nothing_on_a_pipe():
    out = io.StringIO()
    with run_progress(120.0, "demo", stream=out) as progress:
        assert progress is None
    assert out.getvalue() == ""
