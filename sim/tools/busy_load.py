"""Busy processes for ``flowtrack bench --load N``: pure CPU spinners that share the machine
while the planner is measured (issue 29: a real-time planner shares its computer with other
work).  :func:`busy_processes` starts them, waits until each spins, and always stops them,
on an error or Ctrl-C too; a spinner whose parent is gone (the bench killed) stops by itself
within about a tenth of a second."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys

SPINNER = (
    "import os, sys\n"
    "parent = int(sys.argv[1])\n"
    "sys.stdout.write('spinning\\n'); sys.stdout.flush()\n"
    "while os.getppid() == parent:\n"
    "    x = 0\n"
    "    for i in range(200000):\n"
    "        x += i\n"
)
"""The spinner: a tight Python loop (one core), checking every ~10 ms that its parent lives."""


@contextlib.contextmanager
def busy_processes(n: int):
    """``n`` busy processes (Popen objects) for the length of the ``with`` block."""
    if n < 0:
        raise ValueError(f"busy_processes: n must be >= 0, got {n}")
    procs: list[subprocess.Popen] = []
    try:
        for _ in range(n):
            procs.append(subprocess.Popen([sys.executable, "-c", SPINNER, str(os.getpid())],
                                          stdin=subprocess.DEVNULL, stdout=subprocess.PIPE))
        for p in procs:
            if p.stdout.readline().strip() != b"spinning":
                raise RuntimeError(f"busy_processes: spinner {p.pid} did not start")
        yield procs
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
            if p.stdout is not None:
                p.stdout.close()
