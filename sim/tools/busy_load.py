"""The planner measured while other work shares the machine (``flowtrack bench --load N`` and
the ``*_loaded_1`` keys; issue 29: a real-time planner shares its computer with other work).
:func:`busy_processes` starts pure CPU spinners, waits until each spins, and always stops
them, on an error or Ctrl-C too (a spinner whose parent is gone, the bench killed, stops by
itself within about a tenth of a second); :func:`loaded_flights` flies the planner's flights
under them."""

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
            procs.append(
                subprocess.Popen(
                    [sys.executable, "-c", SPINNER, str(os.getpid())], stdin=subprocess.DEVNULL, stdout=subprocess.PIPE
                )
            )
        for p in procs:
            assert p.stdout is not None  # opened with stdout=PIPE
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


def loaded_flights(scenario) -> dict[str, float]:
    """planner_ms_mean, _max, _p99 (as configured), planner_ms_mean_1_thread and _max_1_thread
    (numba's threads set to 1) and kernel_serial_share from four flights of ``scenario`` in the
    order configured, one thread, one thread, configured (a drift of the machine's load
    cancels), the cycles of each pair pooled."""
    import numba
    import numpy as np

    from flowtrack.sim.run.loop import run_scenario

    ms: dict[bool, list] = {True: [], False: []}
    kernels = []  # the configured flights' kernel backends (their serial calls)

    def keep(planner):
        kernels.append(planner.avoid.optimizer._kernel)

    for configured in (True, False, False, True):
        before = numba.get_num_threads()
        if not configured:
            numba.set_num_threads(1)
        try:
            r = run_scenario(scenario, on_planner=keep if configured else None)
        finally:
            numba.set_num_threads(before)
        ms[configured].append(r.planner.planner_ms)
    a, one = np.concatenate(ms[True]), np.concatenate(ms[False])
    calls = sum(getattr(k, "calls", 0) for k in kernels)
    return {
        "planner_ms_mean": float(np.mean(a)),
        "planner_ms_max": float(np.max(a)),
        "planner_ms_p99": float(np.percentile(a, 99)),
        "planner_ms_mean_1_thread": float(np.mean(one)),
        "planner_ms_max_1_thread": float(np.max(one)),
        "kernel_threads": float(kernels[0].threads),
        "kernel_serial_share": sum(getattr(k, "serial_calls", 0) for k in kernels) / max(calls, 1),
    }
