"""Process-level glue the batch-running commands share (``flowtrack batch``, ``falsify``,
``batch --triage``): a ``--runner MODULE:FUNCTION`` loaded, and SIGTERM turned into the
KeyboardInterrupt a batch already handles (it keeps every finished row and exits 130)."""

from __future__ import annotations

import importlib

from flowtrack.sim.batch.engines import Runner
from flowtrack.sim.batch.plan import BatchError


def load_runner(text: str) -> Runner:
    """The function ``MODULE:FUNCTION`` names (BatchError, with the option quoted, otherwise)."""
    module, _, name = text.partition(":")
    if not name:
        raise BatchError(f"--runner {text!r}: expected MODULE:FUNCTION")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise BatchError(f"--runner {text!r}: {exc}") from None


def sigterm_to_interrupt(signum, frame):
    """A SIGTERM handler: raise KeyboardInterrupt (a batch's own stop)."""
    raise KeyboardInterrupt
