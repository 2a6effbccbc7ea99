"""Threads that never hurt (planner/optimize/cores.py): the measure of the other processes'
load, its hysteresis, and the busy processes of ``flowtrack bench --load`` (sim/tools/busy_load.py)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from flowtrack.planner.optimize import cores
from flowtrack.planner.optimize.cores import BUSY_HIGH, BUSY_LOW, STALE_S, WINDOW_S, CoreMonitor


class _Machine:
    """Two CPUs at 100 ticks a second, this process using ``own`` cores and others ``other``."""

    def __init__(self):
        self.t = 0.0
        self.cpu = 0.0
        self.idle = self.total = 0
        self.own, self.other = 1.0, 0.0

    def advance(self, seconds: float):
        self.t += seconds
        self.cpu += self.own * seconds
        ticks = round(200 * seconds)
        self.total += ticks
        self.idle += round(ticks * max(0.0, 2.0 - self.own - self.other) / 2.0)

    def monitor(self) -> CoreMonitor:
        return CoreMonitor(
            clock=lambda: self.t, own_cpu=lambda: self.cpu, read=lambda: (self.idle, self.total), cpus=frozenset({0, 1})
        )


def _windows(m: _Machine, mon: CoreMonitor, n: int) -> list[bool]:
    out = []
    for _ in range(n):
        m.advance(1.01 * WINDOW_S)
        out.append(mon.allows(2))
    return out


def test_a_busy_other_core_makes_the_batches_serial_and_a_quiet_one_parallel_again():
    m = _Machine()
    mon = m.monitor()
    assert _windows(m, mon, 3) == [True] * 3 and mon.other_cores == 0.0
    m.other = 1.0  # one busy process
    assert _windows(m, mon, 3) == [False] * 3 and mon.other_cores > BUSY_HIGH
    m.other = 0.0  # gone: back once the smoothed load is below BUSY_LOW (two windows of SMOOTHING 0.6)
    assert _windows(m, mon, 3) == [False, True, True] and mon.other_cores <= BUSY_LOW
    assert mon.switches == 2


def test_the_choice_holds_between_readings_and_in_the_band_between_the_thresholds():
    m = _Machine()
    mon = m.monitor()
    m.other = 1.0
    m.advance(WINDOW_S / 2)  # within a window: not read, the last choice stands
    assert mon.allows(2)
    m.advance(0.51 * WINDOW_S)
    assert not mon.allows(2)
    m.other = 0.5 * (BUSY_HIGH + BUSY_LOW) + 0.05  # between the thresholds: it stays serial ...
    assert _windows(m, mon, 6) == [False] * 6
    m.other = 0.0
    _windows(m, mon, 4)
    m.other = 0.5 * (BUSY_HIGH + BUSY_LOW) - 0.05  # ... and parallel, coming from below
    assert _windows(m, mon, 6) == [True] * 6


def test_its_own_threads_are_not_the_load():
    # This process on both CPUs (two kernel threads busy) leaves nothing idle: still no load.
    m = _Machine()
    m.own = 2.0
    mon = m.monitor()
    assert _windows(m, mon, 4) == [True] * 4 and mon.other_cores == 0.0


def test_one_thread_one_cpu_or_nothing_to_read():
    m = _Machine()
    assert not m.monitor().allows(1)
    one_cpu = CoreMonitor(clock=lambda: m.t, own_cpu=lambda: m.cpu, read=lambda: (0, 1), cpus=frozenset({0}))
    assert not one_cpu.allows(2)
    blind = CoreMonitor(read=lambda: None, cpus=frozenset({0, 1}))  # no /proc/stat: as configured
    assert blind.allows(2) and blind.allows(4)


@pytest.mark.skipif(not os.path.exists("/proc/stat"), reason="reads Linux's /proc/stat")
def test_the_proc_stat_reading_of_this_machine():
    # private on purpose: the /proc/stat reader the monitor is built on
    idle, total = cores._read_stat(frozenset(os.sched_getaffinity(0)))
    assert 0 <= idle <= total and total > 0
    assert cores._read_stat(frozenset({10**6})) is None  # no such CPU: nothing to measure with
    assert isinstance(cores.monitor(), CoreMonitor) and cores.monitor() is cores.monitor()


def test_pinned_monitors():
    assert cores.Pinned(True).allows(2) and not cores.Pinned(True).allows(1)
    assert not cores.Pinned(False).allows(2)


# ----------------------------------------------------------------------------------------------
# flowtrack bench --load


def test_busy_processes_spin_for_the_block_and_stop_after_it_also_on_an_error():
    from flowtrack.sim.tools.busy_load import busy_processes

    with pytest.raises(KeyboardInterrupt):
        with busy_processes(2) as procs:
            assert len(procs) == 2 and all(p.poll() is None for p in procs)
            pids = [p.pid for p in procs]
            raise KeyboardInterrupt
    assert all(p.poll() is not None for p in procs)
    assert not any(os.path.exists(f"/proc/{pid}") and _state(pid) != "Z" for pid in pids)
    with busy_processes(0) as none:
        assert none == []
    with pytest.raises(ValueError, match="n must be >= 0"):
        with busy_processes(-1):
            pass


def _state(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0]
    except OSError:
        return "gone"


def test_a_spinner_whose_parent_died_stops_by_itself():
    # The bench killed (SIGKILL: no finally runs) must not leave a spinner behind.
    code = (
        "from flowtrack.sim.tools.busy_load import busy_processes\n"
        "import os, signal\n"
        "with busy_processes(1) as p:\n"
        "    print(p[0].pid, flush=True)\n"
        "    os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    parent = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert parent.returncode == -9
    pid = int(parent.stdout.split()[0])
    deadline = 50  # polls of 0.2 s: a condition waited for, not a time asserted
    import time

    while deadline and os.path.exists(f"/proc/{pid}") and _state(pid) not in ("Z", "gone"):
        time.sleep(0.2)
        deadline -= 1
    assert _state(pid) in ("Z", "gone")


def test_bench_ratios_and_the_load_option(capsys):
    import argparse

    from flowtrack.sim.tools import bench

    # private on purpose: the ratio rule itself, without a bench run
    r = bench._ratios({"planner_ms_mean": 0.4, "point_mass_rtf": 250.0, "jsbsim_bare_steps_per_s": 120000.0})
    assert r == {
        "planner_cycle_bare_steps": 0.4 * 120000.0 / 1000.0,
        "point_mass_rtf_share_of_bare": 250.0 / (120000.0 / 120.0),
    }
    assert bench._ratios({"planner_ms_mean": 0.4, "point_mass_rtf": 250.0}) == {}
    parser = argparse.ArgumentParser()
    bench.register_cli(parser.add_subparsers())
    assert parser.parse_args(["bench", "--only", "planner", "--load", "2"]).load == 2
    assert parser.parse_args(["bench"]).load == 0
    args = parser.parse_args(["bench", "--only", "planner", "--load", "-1"])
    assert args.func(args) == 2
    assert "--load must be a whole number >= 0, got -1" in capsys.readouterr().err
    args = parser.parse_args(["bench", "--load", "1"])
    assert args.func(args) == 2  # the planner part only
    assert "use it with --only planner" in capsys.readouterr().err
    args = parser.parse_args(["bench", "--set", "planner.profile=tight"])
    assert args.func(args) == 2  # --set too changes the planner part only
    assert "--set changes the planner part only" in capsys.readouterr().err
    args = parser.parse_args(["bench", "--only", "planner", "--set", "planner.bogus=1"])
    assert args.func(args) == 2  # refused before any flight, naming the file and the key
    assert "obstacle-field.toml: planner.bogus: not a key" in capsys.readouterr().err
    args = parser.parse_args(["bench", "--only", "planner", "--set", "planner.profile"])
    assert args.func(args) == 2  # an item without "=" is refused too
    assert "flowtrack bench: --set: bad override 'planner.profile': expected KEY=VALUE" in capsys.readouterr().err


def test_loaded_flights_pool_two_flights_of_each_and_restore_numbas_threads():
    import numba

    from flowtrack.sim.scenario.loader import load_scenario
    from flowtrack.sim.scenario.paths import SCENARIOS_DIR
    from flowtrack.sim.tools.busy_load import loaded_flights

    sc = load_scenario(
        SCENARIOS_DIR / "obstacle-field.toml",
        model="point-mass",
        overrides={"planner.optimize": True, "duration_s": 3.0},
    )
    before = numba.get_num_threads()
    out = loaded_flights(sc)
    assert numba.get_num_threads() == before
    assert set(out) == {
        "planner_ms_mean",
        "planner_ms_max",
        "planner_ms_p99",
        "planner_ms_mean_1_thread",
        "planner_ms_max_1_thread",
        "kernel_threads",
        "kernel_serial_share",
    }
    assert out["planner_ms_max"] >= out["planner_ms_p99"] >= 0.0 and out["planner_ms_max_1_thread"] > 0.0
    from flowtrack.planner.optimize.chunks import kernel_threads

    assert out["kernel_threads"] == kernel_threads() and 0.0 <= out["kernel_serial_share"] <= 1.0


def test_after_a_stale_gap_the_batches_run_serial_until_a_window_is_measured():
    m = _Machine()
    mon = m.monitor()
    assert _windows(m, mon, 2) == [True, True]
    m.advance(2.0 * STALE_S)  # no batch for a while (between two flights) ...
    m.other = 1.0  # ... and a busy process started meanwhile
    assert mon.allows(2) is False and mon.pending  # the load is unknown: serial
    m.advance(0.5 * WINDOW_S)
    assert mon.allows(2) is False  # still inside the new window
    assert _windows(m, mon, 2) == [False, False] and not mon.pending  # the window saw the busy process
    quiet = _Machine()
    mon = quiet.monitor()
    assert _windows(quiet, mon, 1) == [True]
    quiet.advance(2.0 * STALE_S)
    assert mon.allows(2) is False  # on a quiet machine the gap costs one window
    assert _windows(quiet, mon, 1) == [True]
