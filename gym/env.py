"""``flowtrack/Track-v0``: one scenario as a Gymnasium environment, one step per planning cycle.

The episode is the closed loop of ``flowtrack run`` (:func:`flowtrack.sim.run.loop.run_scenario`: the
same truth, sensor, vehicle, histories and metrics), flown in a helper thread whose planner is the
agent (:mod:`flowtrack.gym.flight`).  docs/gym.md is the user's guide.

- **episode seed**: ``reset(seed=s)`` flies ``flowtrack run --seed s``; ``reset()`` draws the
  episode's seed from the env's ``np_random`` (so a seeded env's later episodes are reproducible);
  ``info["seed"]`` names it.
- **observation**: :mod:`flowtrack.gym.observation` (the UAV, the target's fix or EKF estimate,
  the K nearest known obstacles, fixed size).
- **action** (``action="guidance"``, default): (course rad, climb angle rad, course-rate
  feed-forward rad/s) in the box [−π, π] × [−γ_dive, γ_climb] × [−ω_max, ω_max] (ω_max = g tan φ_max / V0);
  ``action="direction"``: a velocity direction (3,) in [−1, 1]³, normalised (all zero: hold the
  course, level), flown with no feed-forward.  Either is clipped to the UAV's limits the way the
  baselines clip theirs (a course outside ±π wrapped, the climb inside its limits and never out
  of the altitude band, the rate inside ±ω_max) and flown at V0.
- **reward** of a step, at the next planning cycle (or the run's last tick), from the truth:
  r = −e_r − e_h − (1 − c/m)₊² − 100·[terminated], with e_r = |d − r_d| / r_d (d the horizontal
  distance to the true target), e_h = |z − z_target − h*| / r_d, c the clearance to the nearest
  true obstacle surface present (m) and m = ``safety_margin_m``.
- **terminated** when a planning cycle finds the UAV inside an obstacle (the run is stopped there:
  termination ``stopped``), or when the run ends early (diverged, ground impact); a pass through
  an obstacle between two cycles is counted in the metrics' ``collisions`` but does not end the
  episode.  **truncated** at the run's last tick (``duration_s``); when that tick is a planning
  cycle the env answers it with the step's action (a command there is recorded, never flown), so
  an episode of ``duration_s`` at the planner rate f has ⌈duration_s·f⌉ steps.
- **info**, every step: ``time_s``, ``uav`` (UavState), ``target_fix``, ``obstacle_fixes`` (a
  planner's inputs, so a flowtrack planner can be the policy), ``clearance_m``, ``seed``; when
  the episode ends also ``metrics`` (as in metrics.json; ``planner_ms_*`` time the agent: from
  the cycle handed over to its action), ``termination``, ``termination_message``, ``passed``
  (the file's ``[expect]``), ``result`` (the RunResult) and, rendered, ``recording``.
- ``render_mode="rerun"``: each episode that ends through ``step`` is written as the recording
  ``flowtrack run`` writes (:func:`flowtrack.sim.recording.writer.write_recording`) to ``recording_path``.
"""

from __future__ import annotations

import difflib
import math
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from flowtrack.gym.flight import Cycle, Flight
from flowtrack.gym.observation import TARGET_MODES, Observer, observation_space
from flowtrack.planner.baselines.common import guidance as limited_guidance
from flowtrack.planner.lgvf_ifds import PREDICTION_STEPS
from flowtrack.planner.types import Guidance, PlannerDiagnostics, UavState, wrap_pi
from flowtrack.sim.run.loop import tick_count, uav_limits
from flowtrack.sim.run.results import RunResult, Termination
from flowtrack.sim.scenario.loader import load_scenario
from flowtrack.sim.scenario.paths import resolve_scenario, scenario_dirs
from flowtrack.sim.world.clearance import signed_distance
from flowtrack.sim.world.truth import ObstacleTruth, TargetTruth

#: Subtracted from the reward of the step that terminates the episode (a collision, a diverged run).
TERMINATION_PENALTY = 100.0
ACTIONS = ("guidance", "direction")
DEFAULT_RECORDING = "runs/gym/{scenario}-{model}-seed{seed}.rrd"
_NAN3 = (math.nan, math.nan, math.nan)


def _bad(name: str, text: str) -> ValueError:
    return ValueError(f"flowtrack.gym.TrackEnv: {name}: {text}")


class TrackEnv(gymnasium.Env):
    """A scenario (a file or a bundled name) as an environment (module docstring)."""

    metadata = {"render_modes": ["rerun"], "render_fps": 10}

    def __init__(
        self,
        scenario: str | Path = "tower-and-dome",
        *,
        model: str | None = None,
        target: str = "ekf",
        k_obstacles: int = 4,
        action: str = "guidance",
        overrides: dict[str, Any] | None = None,
        render_mode: str | None = None,
        recording_path: str | Path = DEFAULT_RECORDING,
    ):
        if render_mode not in (None, "rerun"):
            raise _bad("render_mode", f'must be None or "rerun", got {render_mode!r}')
        if action not in ACTIONS:
            raise _bad("action", f'must be "guidance" or "direction", got {action!r}')
        if target not in TARGET_MODES:
            raise _bad("target", f'must be "fix" or "ekf", got {target!r}')
        if isinstance(k_obstacles, bool) or not isinstance(k_obstacles, (int, np.integer)) or k_obstacles < 1:
            raise _bad("k_obstacles", f"must be an integer of at least 1, got {k_obstacles!r}")
        if overrides is not None and not isinstance(overrides, dict):
            raise _bad(
                "overrides", f"must be a dict of scenario keys (as --set takes them), got {type(overrides).__name__}"
            )
        try:
            str(recording_path).format(scenario="s", model="m", seed=0, episode=0)
        except (KeyError, IndexError, ValueError) as exc:
            raise _bad(
                "recording_path",
                f"{recording_path!r} may name only {{scenario}}, {{model}}, {{seed}}, "
                f"{{episode}} ({type(exc).__name__}: {exc})",
            ) from None
        self.path = _scenario_path(scenario)
        self.model, self.overrides, self.target_mode = model, dict(overrides or {}), target
        self.k, self.action_kind, self.render_mode = int(k_obstacles), action, render_mode
        self.recording_template = str(recording_path)
        # Loaded now so a bad file, key or model is an error of make(), not of the first reset.
        self.scenario = load_scenario(self.path, overrides=self.overrides, model=model)
        self.limits = uav_limits(self.scenario)
        self.known_obstacles = tuple(o.known() for o in self.scenario.obstacles)
        self.metadata = {**self.metadata, "render_fps": self.scenario.planner.tracking.rate_hz}
        lim = self.limits
        rate = lim.max_turn_rate_rad_s
        if action == "guidance":
            self.action_space = spaces.Box(
                np.array([-math.pi, -lim.max_dive_rad, -rate]),
                np.array([math.pi, lim.max_climb_rad, rate]),
                dtype=np.float64,
            )
        else:
            self.action_space = spaces.Box(-1.0, 1.0, (3,), dtype=np.float64)
        self.observation_space = observation_space(self.k)
        self._flight: Flight | None = None
        self._episodes = 0
        self._ended = True

    # ------------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options:
            raise _bad("reset options", f"none are taken, got {sorted(options)}")
        self._stop("reset() began a new episode")
        episode_seed = int(seed) if seed is not None else int(self.np_random.integers(0, 2**31 - 1))
        s = load_scenario(self.path, overrides=self.overrides, model=self.model, seed=episode_seed)
        self.scenario, self.seed_of_episode = s, episode_seed
        rate = s.uav.rate_hz
        n_ticks = tick_count(s.duration_s, rate)
        # The target's truth at every tick, as the loop computes it (the reward's d and z_target).
        self._rate, self._target_m = rate, TargetTruth(s.target, s.path).states(np.arange(n_ticks) / rate)[0]
        self._obstacles = [ObstacleTruth(o) for o in s.obstacles]
        self.known_obstacles = tuple(o.known() for o in s.obstacles)
        self._observer = Observer(s.planner, self.known_obstacles, self.k, self.target_mode)
        self._flight = flight = Flight(s)
        self._last_tick_s = (n_ticks - 1) / rate
        self._episodes += 1
        if not flight.running:
            assert flight.result is not None, "a flight that ended without an error has its result"
            raise RuntimeError(
                f"{s.path}: the run ended before its first planning cycle "
                f"({flight.result.termination.value}: {flight.result.termination_message})"
            )
        self._ended = False
        obs = self._observe()
        info = self._info()
        cycle = self._cycle()
        info["clearance_m"] = self._reward(cycle.time_s, np.asarray(cycle.uav.position_m))[1]
        return obs, info

    def step(self, action):
        if self._ended or self._flight is None or not self._flight.running:
            raise RuntimeError("flowtrack.gym.TrackEnv: step() before reset() or after the episode ended; call reset()")
        flight = self._flight
        if flight.answer(self._guidance(action)):
            cycle = self._cycle()
            reward, clearance, inside = self._reward(cycle.time_s, np.asarray(cycle.uav.position_m))
            obs, info = self._observe(), self._info()
            info["clearance_m"] = clearance
            if inside is not None:
                # A collision ends the episode: the run stops here and keeps its metrics.
                stopped = flight.stop(f"the UAV is inside {inside} (the episode terminated)")
                assert stopped is not None, "stop() without quiet raises the loop's error instead of None"
                info.update(self._finish(stopped))
                return obs, reward - TERMINATION_PENALTY, True, False, info
            if cycle.time_s != self._last_tick_s:
                return obs, reward, False, False, info
            # The run's last tick is a planning cycle: its command is recorded but never flown, so
            # the env answers it with the same action and the episode ends here.
            if flight.answer(self._guidance(action)):
                raise RuntimeError(
                    f"flowtrack.gym.TrackEnv: a planning cycle after the run's last tick ({self._last_tick_s:g} s)"
                )
        # The run ended: the observation, reward and info of its last tick.
        result = flight.result
        assert result is not None, "answer() was False: the run ended with this result"
        uav = _last_state(result)
        reward, clearance, _ = self._reward(uav.time_s, np.asarray(uav.position_m))
        obs = self._observer.observe(uav.time_s, uav, None, {})
        info = {
            "time_s": uav.time_s,
            "uav": uav,
            "target_fix": None,
            "obstacle_fixes": {},
            "seed": self.seed_of_episode,
            "clearance_m": clearance,
            **self._finish(result),
        }
        if result.termination is Termination.COMPLETED:
            return obs, reward, False, True, info
        return obs, reward - TERMINATION_PENALTY, True, False, info

    def render(self):
        """Nothing to return: with ``render_mode="rerun"`` each episode's recording is written when
        it ends (``info["recording"]``)."""
        return None

    def close(self):
        self._stop("the env was closed")
        super().close()

    def __del__(self):
        try:
            self._stop("the env was dropped")
        except Exception:
            pass

    # ------------------------------------------------------------------------------------------
    def _stop(self, reason: str) -> None:
        flight = getattr(self, "_flight", None)
        if flight is not None and flight.running:
            flight.stop(reason, quiet=True)
        self._ended = True

    def _finish(self, result: RunResult) -> dict:
        self._ended = True
        out: dict[str, Any] = {
            "metrics": result.metrics.as_dict(),
            "termination": result.termination.value,
            "termination_message": result.termination_message,
            "passed": result.passed,
            "result": result,
        }
        if self.render_mode == "rerun":
            out["recording"] = self._record(result)
        return out

    def _record(self, result: RunResult) -> Path:
        from flowtrack.sim.recording.writer import write_recording

        s = self.scenario
        path = Path(
            self.recording_template.format(scenario=s.name, model=s.uav.model, seed=s.seed, episode=self._episodes)
        )
        path.parent.mkdir(parents=True, exist_ok=True)
        write_recording(
            result,
            path,
            standoff_radius_m=s.planner.tracking.standoff_radius_m,
            standoff_height_m=s.planner.tracking.standoff_height_m,
            safety_margin_m=s.planner.avoidance.safety_margin_m,
            expect=s.expect,
        )
        return path

    def _cycle(self) -> Cycle:
        """The planning cycle the episode's flight waits in."""
        assert self._flight is not None and self._flight.cycle is not None, "asked only while the flight runs"
        return self._flight.cycle

    def _observe(self) -> dict:
        c = self._cycle()
        return self._observer.observe(c.time_s, c.uav, c.target_fix, c.obstacle_fixes)

    def _info(self) -> dict:
        c = self._cycle()
        return {
            "time_s": c.time_s,
            "uav": c.uav,
            "target_fix": c.target_fix,
            "obstacle_fixes": c.obstacle_fixes,
            "seed": self.seed_of_episode,
        }

    def _guidance(self, action) -> Guidance:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (3,):
            raise _bad("action", f"must have shape (3,), got {a.shape}")
        if not np.isfinite(a).all():
            raise _bad("action", f"must be finite, got {a.tolist()}")
        c = self._cycle()
        if self.action_kind == "guidance":
            course = float(a[0]) if -math.pi <= a[0] <= math.pi else wrap_pi(float(a[0]))
            climb, rate = float(a[1]), float(a[2])
        else:
            if not a.any():  # no direction: hold the course, level
                course, climb, rate = c.uav.course_rad, 0.0, 0.0
            else:
                course, climb, rate = math.atan2(a[1], a[0]), math.atan2(a[2], math.hypot(a[0], a[1])), 0.0
        g = limited_guidance(c.time_s, c.uav, self.limits, course, climb, rate)
        return Guidance(
            g.time_s,
            g.velocity_mps,
            g.course_rad,
            g.climb_rad,
            g.course_rate_rad_s,
            g.speed_mps,
            self._diagnostics(c.time_s),
        )

    def _diagnostics(self, time_s: float) -> PlannerDiagnostics | None:
        """The env's EKF estimate (the one LGVF-IFDS holds, whatever the observation shows), for the
        run's ``target_estimate_rmse_m`` and the recording; None before the first fix."""
        est = self._observer.estimate(time_s)
        if est is None:
            return None
        tracker = self._observer.trackers.target
        predicted, _ = tracker.predict_path(time_s, PREDICTION_STEPS, self.scenario.planner.optimiser.horizon_step_s)
        return PlannerDiagnostics(
            est.position_m, est.velocity_mps, est.position_cov_m2, predicted, np.zeros((0, 3)), _NAN3
        )

    def _reward(self, t: float, p: np.ndarray) -> tuple[float, float, str | None]:
        """The reward at time ``t`` for the UAV at ``p`` (module docstring, without the termination
        penalty), the clearance c (m; inf with no obstacle present) and the obstacle it is inside."""
        track = self.scenario.planner.tracking
        tp = self._target_m[int(round(t * self._rate))]
        r_d = track.standoff_radius_m
        e_r = abs(math.hypot(p[0] - tp[0], p[1] - tp[1]) - r_d) / r_d
        e_h = abs(p[2] - tp[2] - track.standoff_height_m) / r_d
        clearance, inside = math.inf, None
        for o in self._obstacles:
            if not o.present(t):
                continue
            rel = p - (o.anchor(t) - np.asarray(o.spec.geometry.anchor_m))
            c = float(signed_distance(o.spec.geometry, rel[None, :])[0])
            if c < clearance:
                clearance = c
            if c < 0.0 and inside is None:
                inside = o.spec.name
        margin = max(self.scenario.planner.avoidance.safety_margin_m, 1e-9)
        near = max(0.0, 1.0 - clearance / margin) ** 2 if math.isfinite(clearance) else 0.0
        return -(e_r + e_h) - near, clearance, inside


def _scenario_path(scenario: str | Path) -> Path:
    """The scenario file of a path or a name (as ``flowtrack run`` finds it); a ValueError that
    names the bundled scenarios (and the closest) when there is none."""
    if not isinstance(scenario, (str, Path)):
        raise _bad("scenario", f"must be a scenario file or a bundled name, got {type(scenario).__name__}")
    path = resolve_scenario(scenario)
    if path.is_file():
        return path
    names = sorted({p.stem for d in scenario_dirs() if d.is_dir() for p in d.glob("*.toml")})
    close = difflib.get_close_matches(Path(scenario).stem, names, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    raise _bad(
        "scenario",
        f"{str(scenario)!r} is neither a scenario file nor a scenario name{hint} (by name: {', '.join(names)})",
    )


def _last_state(result: RunResult) -> UavState:
    """The UAV's state at the run's last tick (the end of an episode: no planning cycle there)."""
    v = result.vehicle
    roll, pitch, yaw = (float(x) for x in v.attitude_rad[-1])
    px, py, pz = (float(x) for x in v.uav_position_m[-1])
    vx, vy, vz = (float(x) for x in v.uav_velocity_mps[-1])
    return UavState(
        float(v.time_s[-1]),
        (px, py, pz),
        (vx, vy, vz),
        float(v.airspeed_mps[-1]),
        float(v.course_rad[-1]),
        float(v.climb_rad[-1]),
        roll,
        pitch,
        yaw,
    )
