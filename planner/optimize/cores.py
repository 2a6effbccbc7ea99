"""Whether a batch of rollouts may use its second kernel thread now: threads that never hurt
(docs/method.md §6.6, "Threads under load").

A batch split over two threads waits for the slower: when another process keeps the other
core busy, the second thread waits for it and the batch takes longer than on one thread
(issue 29: one busy process made the planner's mean cycle 1.2–1.4 ms on two threads against
0.5–0.7 ms on one, its slowest 53–116 ms).  So the machine's idle capacity is measured, at
most once a :data:`WINDOW_S` of wall time: the cores of this process's CPU set that were
neither idle nor running this process (``/proc/stat`` against :func:`time.process_time`),
smoothed, with hysteresis: the kernels go serial once other work holds :data:`BUSY_HIGH` of
a core beyond what the extra threads leave, and parallel again below :data:`BUSY_LOW`.  After
:data:`STALE_S` without a batch the load is unknown: serial until a new window is measured.
A serial call runs on one chunk, the very path of a one-thread run; the costs are the same
bits either way (chunks.py), so flights do not depend on the choice.  Without ``/proc/stat``
(not Linux) the kernels keep their threads, as before.
"""

from __future__ import annotations

import os
import time

WINDOW_S = 0.1
"""Wall seconds between two readings of the machine (a reading costs about 20 µs)."""

BUSY_HIGH = 0.5
"""Cores of other work (beyond the cores the kernel threads leave free) from which the batches
go serial."""

BUSY_LOW = 0.25
"""... and below which they are split over the threads again."""

SMOOTHING = 0.6
"""Weight of the newest window in the smoothed load."""

STALE_S = 0.25
"""Wall seconds without a batch after which the last reading no longer says anything (between two
flights, or while no obstacle was active): the next batches run serial until a window has been
measured again.  A wrong guess costs asymmetrically: a batch split over a core that another
process has taken in the meantime waits for it on every parallel region (tens of ms), a serial
one is only slower by its share of the split (bench: the first batches of a flight that starts
just after a busy process did)."""


def _read_stat(cpus: frozenset[int]) -> tuple[int, int] | None:
    """(idle, total) clock ticks of the CPUs ``cpus`` since boot, or None without /proc/stat."""
    try:
        with open("/proc/stat", "rb") as fh:
            text = fh.read(16384)
    except OSError:
        return None
    idle = total = 0
    for line in text.split(b"\n")[1:]:
        if not line.startswith(b"cpu"):
            break
        name, *fields = line.split()
        if int(name[3:]) not in cpus:
            continue
        v = [int(x) for x in fields[:8]]  # user nice system idle iowait irq softirq steal
        idle += v[3] + v[4]
        total += sum(v)
    return (idle, total) if total > 0 else None


class CoreMonitor:
    """The load of other processes on this process's CPUs (:attr:`other_cores`, smoothed), and
    whether a batch may use ``threads`` threads now (:meth:`allows`).  ``clock``, ``own_cpu``
    and ``read`` are injectable for tests (wall seconds, this process's CPU seconds, and
    (idle, total) ticks or None)."""

    def __init__(
        self, clock=time.perf_counter, own_cpu=time.process_time, read=None, cpus: frozenset[int] | None = None
    ):
        if cpus is None:
            cpus = frozenset(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else frozenset()
        self.cpus = cpus
        self._clock, self._own = clock, own_cpu
        self._read = read if read is not None else (lambda: _read_stat(self.cpus))
        self.other_cores = 0.0
        self.serial = False
        self.switches = 0  # times the choice changed (flowtrack bench)
        self.pending = False  # a window started after a stale reading, not measured yet: serial
        self._last = self._sample()

    def _sample(self):
        stat = self._read()
        return None if stat is None else (self._clock(), self._own(), stat)

    def allows(self, threads: int) -> bool:
        """Whether a batch split over ``threads`` threads should be now (False: on one)."""
        if threads <= 1 or len(self.cpus) == 1:
            return False
        if self._last is None:
            return True  # nothing to measure with: the threads as configured
        elapsed = self._clock() - self._last[0]
        if elapsed >= STALE_S:
            self._last = self._sample()  # a new window starts now; serial until it is measured
            self.pending = self._last is not None
        elif elapsed >= WINDOW_S:
            self._update(threads)
            self.pending = False
        return not (self.serial or self.pending)

    def _update(self, threads: int) -> None:
        new = self._sample()
        if new is None:
            return
        (t0, c0, (i0, n0)), (t1, c1, (i1, n1)) = self._last, new
        self._last = new
        if n1 <= n0 or t1 <= t0:
            return  # the ticks have not moved yet: keep the estimate
        cores = len(self.cpus)
        busy = cores * (1.0 - (i1 - i0) / (n1 - n0))  # cores not idle, ours included
        other = max(0.0, busy - (c1 - c0) / (t1 - t0))
        self.other_cores += SMOOTHING * (other - self.other_cores)
        spare = self.other_cores - max(0, cores - threads)  # other work the free cores cannot take
        serial = spare >= BUSY_HIGH if not self.serial else spare > BUSY_LOW
        if serial != self.serial:
            self.serial = serial
            self.switches += 1


class Pinned:
    """A monitor whose answer is fixed: ``split`` True keeps the threads whatever the load,
    False keeps every batch on one thread (tests; or a machine whose cores are one's own).
    Install it as the process's with ``cores._MONITOR = Pinned(...)``."""

    def __init__(self, split: bool):
        self.split = bool(split)

    def allows(self, threads: int) -> bool:
        return self.split and threads > 1


_MONITOR: CoreMonitor | Pinned | None = None


def monitor() -> CoreMonitor | Pinned:
    """The process's CoreMonitor (the load is the machine's, not a planner's)."""
    global _MONITOR
    if _MONITOR is None:
        _MONITOR = CoreMonitor()
    return _MONITOR
