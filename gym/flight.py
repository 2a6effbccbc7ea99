"""One episode's closed loop in a helper thread, paused at every planning cycle.

:class:`Flight` runs :func:`flowtrack.sim.run.loop.run_scenario` (the loop of ``flowtrack run``) in a
daemon thread whose planner is an :class:`_Agent`: each planning cycle the agent hands the cycle's
inputs to the env's thread and waits for the guidance to fly.  The two threads never run at the
same time; the protocol is one message each way per cycle.

It cannot hang:

- the env's thread waits for the loop in slices of ``POLL_S`` and gives up, with an error, when
  the loop's thread is gone without a word;
- an exception in the loop's thread is sent to the env's thread and re-raised there;
- :meth:`Flight.stop` (reset or close mid-episode, a collision, an interrupted wait) answers every
  cycle still asked with :class:`~flowtrack.sim.run.loop.StopFlight`, so the run ends (termination
  ``stopped``) and the thread is joined;
- the thread holds only the queues, not the env: an env dropped without ``close`` is collected,
  and its ``__del__`` stops the flight.
"""

from __future__ import annotations

import queue
import threading
from dataclasses import dataclass

from flowtrack.planner.types import Fix, Guidance, UavState
from flowtrack.sim.run.loop import StopFlight, run_scenario
from flowtrack.sim.run.results import RunResult
from flowtrack.sim.scenario.spec import Scenario

#: Seconds between the env thread's looks at whether the loop's thread is still alive.
POLL_S = 0.5


@dataclass(frozen=True, slots=True)
class Cycle:
    """What the loop gives a planner at one planning cycle."""

    time_s: float
    uav: UavState
    target_fix: Fix | None
    obstacle_fixes: dict[str, Fix]


class _Agent:
    """The planner of the helper thread's run: hands each cycle to the env, flies its answer."""

    label = "gym agent"

    def __init__(self, scenario: Scenario, limits, to_env: queue.Queue, to_loop: queue.Queue):
        self.config, self.limits = scenario.planner, limits
        self._to_env, self._to_loop = to_env, to_loop

    def update(self, time_s, uav, target_fix, obstacle_fixes) -> Guidance:
        self._to_env.put(("cycle", Cycle(time_s, uav, target_fix, dict(obstacle_fixes))))
        answer = self._to_loop.get()
        if isinstance(answer, StopFlight):
            raise answer
        return answer


def _run(scenario: Scenario, to_env: queue.Queue, to_loop: queue.Queue) -> None:
    try:
        result = run_scenario(
            scenario, hold_gc=False, make_planner=lambda s, limits, known: _Agent(s, limits, to_env, to_loop)
        )
        to_env.put(("done", result))
    except BaseException as exc:  # re-raised in the env's thread
        to_env.put(("error", exc))


class Flight:
    """The closed loop of one episode; after construction :attr:`cycle` is the first planning cycle."""

    def __init__(self, scenario: Scenario):
        self._to_env: queue.Queue = queue.Queue()
        self._to_loop: queue.Queue = queue.Queue()
        self.cycle: Cycle | None = None
        self.result: RunResult | None = None
        self._thread: threading.Thread | None = threading.Thread(
            target=_run, args=(scenario, self._to_env, self._to_loop), daemon=True, name="flowtrack-gym-flight"
        )
        self._thread.start()
        try:
            self._receive()
        except BaseException:
            self.stop(quiet=True)
            raise

    @property
    def running(self) -> bool:
        return self._thread is not None

    def answer(self, guidance: Guidance) -> bool:
        """Fly ``guidance`` until the next planning cycle (True; :attr:`cycle` is it) or the end of
        the run (False; :attr:`result` is it)."""
        if self._thread is None:
            raise RuntimeError("the flight has ended")
        self._to_loop.put(guidance)
        try:
            return self._receive()
        except BaseException:  # the loop's error, or an interrupt: no cycle is left waiting
            self.stop(quiet=True)
            raise

    def stop(self, reason: str = "the episode ended", *, quiet: bool = False) -> RunResult | None:
        """End the run at the cycle it waits in (termination ``stopped``, the message ``reason``)
        and return its result.  ``quiet``: an error of the loop's thread is dropped (None)."""
        while self._thread is not None:
            self._to_loop.put(StopFlight(reason))
            try:
                self._receive()
            except BaseException:
                if not quiet:
                    raise
                return None
        return self.result

    def _receive(self) -> bool:
        thread = self._thread
        assert thread is not None, "a message is awaited only while the loop's thread is there"
        while True:
            try:
                kind, payload = self._to_env.get(timeout=POLL_S)
                break
            except queue.Empty:
                if not thread.is_alive() and self._to_env.empty():
                    self._thread, self.cycle = None, None
                    raise RuntimeError("the flight's thread ended without a result") from None
        if kind == "cycle":
            self.cycle = payload
            return True
        thread.join()
        self._thread, self.cycle = None, None
        if kind == "error":
            raise payload
        self.result = payload
        return False
