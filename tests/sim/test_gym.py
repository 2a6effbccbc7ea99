"""flowtrack.gym: the Gymnasium environment (docs/gym.md).

Episodes are short (``duration_s`` through ``overrides``, as ``--set`` takes it): the whole file
flies a few simulated minutes, under 20 s of them in 6-DOF.
"""

import math
import threading
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import flowtrack.gym  # noqa: F401 (registers the environments)
from flowtrack.gym.env import TERMINATION_PENALTY, TrackEnv
from flowtrack.planner.interface import build_planner
from flowtrack.planner.types import wrap_pi
from flowtrack.sim.run.loop import run_scenario
from flowtrack.sim.scenario.loader import load_scenario
from flowtrack.sim.scenario.spec import ScenarioError

#: Metrics that time the run or the planner (the agent, in the env): wall-clock, never equal.
TIMING_METRICS = {"planner_ms_mean", "planner_ms_max", "wall_time_s", "real_time_factor"}


def make(scenario="tower-and-dome", duration_s=3.0, env_id="flowtrack/Track-v0", overrides=None, **kwargs):
    return gymnasium.make(
        env_id, scenario=scenario, overrides={"duration_s": duration_s, **(overrides or {})}, **kwargs
    )


def fly(env, seed, policy):
    """One episode: (observations, rewards, the last step's (terminated, truncated, info))."""
    obs, info = env.reset(seed=seed)
    observations, rewards = [obs], []
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs, info))
        observations.append(obs)
        rewards.append(reward)
        if terminated or truncated:
            return observations, rewards, (terminated, truncated, info)


def hold(obs, info):
    return np.array([info["uav"].course_rad + 0.3, 0.05, 0.02])


@pytest.mark.parametrize("env_id", ["flowtrack/Track-v0", "flowtrack/Track6dof-v0"])
def test_check_env_passes(env_id):
    env = make(env_id=env_id, duration_s=2.0)
    with warnings.catch_warnings():
        # Its advice (a normalised action box, bounded observations) is a choice, not a failure.
        warnings.simplefilter("ignore", UserWarning)
        check_env(env.unwrapped)
    env.close()


def test_make_builds_the_models_it_says():
    point, six = make(duration_s=1.0), make(env_id="flowtrack/Track6dof-v0", duration_s=1.0)
    assert point.unwrapped.scenario.uav.model == "point-mass"
    assert six.unwrapped.scenario.uav.model == "aerosonde"
    assert isinstance(point.unwrapped, TrackEnv)


def test_the_same_seed_flies_the_same_episode_and_another_seed_another():
    env = make(scenario="moving-threat", duration_s=4.0)
    first, r1, (_, _, end1) = fly(env, 7, hold)
    second, r2, (_, _, end2) = fly(env, 7, hold)
    other, _, (_, _, end3) = fly(env, 8, hold)
    assert len(first) == len(second) and r1 == r2
    for a, b in zip(first, second):
        assert all(np.array_equal(a[k], b[k]) for k in a)
    v1, v2 = end1["result"].vehicle, end2["result"].vehicle
    assert np.array_equal(v1.uav_position_m, v2.uav_position_m) and np.array_equal(v1.attitude_rad, v2.attitude_rad)
    assert end1["seed"] == 7 and end3["seed"] == 8
    # The seed draws the sensor noise: the target's observed position differs.
    assert not np.array_equal(first[1]["target"], other[1]["target"])
    env.close()


def test_reset_without_a_seed_draws_it_from_the_env_generator():
    env = make(duration_s=1.0)
    env.reset(seed=3)
    _, a = env.reset()
    env2 = make(duration_s=1.0)
    env2.reset(seed=3)
    _, b = env2.reset()
    assert a["seed"] == b["seed"] != 3
    env.close(), env2.close()


@pytest.mark.parametrize(
    "env_id, scenario, duration_s",
    [
        ("flowtrack/Track-v0", "tower-and-dome", 30.0),
        ("flowtrack/Track-v0", "moving-threat", 30.0),
        ("flowtrack/Track6dof-v0", "tower-and-dome", 15.0),
    ],
)
def test_lgvf_ifds_as_a_policy_reproduces_flowtrack_run_exactly(env_id, scenario, duration_s):
    # Tolerance 0: the policy gets the planner's own inputs (info), the env flies its action as
    # the same Guidance (the same floating-point operations as LgvfIfdsPlanner's), and its EKF is
    # the planner's; only the metrics that time the run are wall-clock and differ.
    seed, overrides = 11, {"duration_s": duration_s}
    env = gymnasium.make(env_id, scenario=scenario, overrides=overrides)
    _, info = env.reset(seed=seed)
    s = env.unwrapped.scenario
    planner = build_planner(
        s.planner, env.unwrapped.limits, env.unwrapped.known_obstacles, kind=s.planner_kind, options=s.planner_options
    )

    def policy(obs, info):
        g = planner.update(info["time_s"], info["uav"], info["target_fix"], info["obstacle_fixes"])
        return np.array([g.course_rad, g.climb_rad, g.course_rate_rad_s])

    _, _, (terminated, truncated, end) = fly(env, seed, policy)
    reference = run_scenario(load_scenario(env.unwrapped.path, overrides=overrides, model=s.uav.model, seed=seed))
    assert (terminated, truncated, end["termination"]) == (False, True, "completed")
    got, want = end["metrics"], reference.metrics.as_dict()
    assert set(got) == set(want)
    differ = {k: (got[k], want[k]) for k in want if k not in TIMING_METRICS and got[k] != want[k]}
    assert not differ
    assert got["min_clearance_m"] is not None and got["target_estimate_rmse_m"] is not None
    v, w = end["result"].vehicle, reference.vehicle
    assert np.array_equal(v.uav_position_m, w.uav_position_m) and np.array_equal(v.time_s, w.time_s)
    assert end["passed"] == reference.passed
    env.close()


def test_a_collision_terminates_the_episode_stopped():
    # The tower 150 m east of the UAV; steer at the nearest obstacle's centre.
    env = make(duration_s=30.0, action="direction", overrides={"uav.position_m": [50.0, 150.0, 90.0]})
    observations, rewards, (terminated, truncated, info) = fly(env, 0, lambda obs, info: obs["obstacles"][0][:3])
    assert terminated and not truncated
    assert info["termination"] == "stopped" and "inside tower" in info["termination_message"]
    assert info["metrics"]["collisions"] >= 1 and info["clearance_m"] < 0.0
    assert info["time_s"] < 30.0 and rewards[-1] < -TERMINATION_PENALTY
    assert info["result"].vehicle.time_s[-1] == pytest.approx(info["time_s"])
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.zeros(3))
    env.close()


@pytest.mark.parametrize("duration_s, steps", [(2.0, 20), (2.05, 21)])
def test_truncated_at_duration_s(duration_s, steps):
    env = make(duration_s=duration_s)
    observations, rewards, (terminated, truncated, info) = fly(env, 1, hold)
    assert (terminated, truncated, info["termination"]) == (False, True, "completed")
    assert len(rewards) == steps and info["time_s"] == pytest.approx(duration_s, abs=1e-9)
    result = info["result"]
    assert info["metrics"]["sim_time_s"] == pytest.approx(duration_s, abs=1e-9)
    # The last observation is the run's last tick, and its reward the documented formula there.
    v = result.vehicle
    last = observations[-1]["uav"]
    assert np.array_equal(last[:3], v.uav_position_m[-1]) and np.array_equal(last[3:6], v.uav_velocity_mps[-1])
    s = env.unwrapped.scenario
    r_d, h = s.planner.tracking.standoff_radius_m, s.planner.tracking.standoff_height_m
    rel = v.uav_position_m[-1] - v.target_position_m[-1]
    clearance = min(t.clearance_m[-1] for t in result.obstacles)
    assert info["clearance_m"] == pytest.approx(clearance, abs=1e-9)
    margin = s.planner.avoidance.safety_margin_m
    expected = (
        -abs(math.hypot(rel[0], rel[1]) - r_d) / r_d - abs(rel[2] - h) / r_d - max(0.0, 1.0 - clearance / margin) ** 2
    )
    assert rewards[-1] == pytest.approx(expected, abs=1e-9)
    env.close()


def test_actions_are_clipped_to_the_uav_limits():
    env = make(duration_s=1.0)
    lim = env.unwrapped.limits
    _, _, (_, _, info) = fly(env, 0, lambda obs, info: np.array([4.0, 1.0, 10.0]))
    p = info["result"].planner
    assert np.all(p.course_cmd_rad == wrap_pi(4.0))
    assert np.all(p.climb_cmd_rad == lim.max_climb_rad)
    assert np.all(p.course_rate_cmd_rad_s == lim.max_turn_rate_rad_s)
    _, _, (_, _, info) = fly(env, 0, lambda obs, info: np.array([-1.0, -2.0, -10.0]))
    p = info["result"].planner
    assert np.all(p.climb_cmd_rad == -lim.max_dive_rad) and np.all(p.course_rate_cmd_rad_s == -lim.max_turn_rate_rad_s)
    assert np.allclose(np.linalg.norm(p.guidance_velocity_mps, axis=1), lim.speed_mps)
    env.close()

    env = make(duration_s=1.0, action="direction")
    _, _, (_, _, info) = fly(env, 0, lambda obs, info: np.array([0.0, 1.0, 1.0]))
    p = info["result"].planner
    assert np.all(p.climb_cmd_rad == lim.max_climb_rad) and np.allclose(p.course_cmd_rad, math.pi / 2)
    assert np.all(p.course_rate_cmd_rad_s == 0.0)
    # No direction: hold the course, level.
    _, _, (_, _, info) = fly(env, 0, lambda obs, info: np.zeros(3))
    p, v = info["result"].planner, info["result"].vehicle
    ticks = np.rint(p.time_s * env.unwrapped.scenario.uav.rate_hz).astype(int)
    assert np.all(p.climb_cmd_rad == 0.0) and np.array_equal(p.course_cmd_rad, v.course_rad[ticks])
    env.close()


def test_the_observation_encodes_the_nearest_obstacles_then_empty_slots():
    env = make(duration_s=1.0, k_obstacles=3)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    o = obs["obstacles"]
    assert o.shape == (3, 8) and list(o[:, 7]) == [1.0, 1.0, 0.0]  # tower-and-dome has two
    assert o[0, 6] <= o[1, 6] and not o[2].any()
    env.close()


def test_render_mode_rerun_writes_the_recording(tmp_path):
    env = make(duration_s=1.0, render_mode="rerun", recording_path=str(tmp_path / "{scenario}-{seed}.rrd"))
    _, _, (_, _, info) = fly(env, 4, hold)
    assert info["recording"] == tmp_path / "tower-and-dome-4.rrd" and info["recording"].stat().st_size > 0
    env.close()


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        (
            {"scenario": "tower-and-dom"},
            ValueError,
            r"scenario: 'tower-and-dom' is neither .* did you mean 'tower-and-dome'",
        ),
        ({"scenario": "no/such/file.toml"}, ValueError, "neither a scenario file nor a scenario name"),
        ({"action": "velocity"}, ValueError, r'action: must be "guidance" or "direction", got \'velocity\''),
        ({"target": "truth"}, ValueError, "target: must be"),
        ({"k_obstacles": 0}, ValueError, "k_obstacles: must be an integer of at least 1"),
        ({"render_mode": "human"}, ValueError, "render_mode"),
        ({"overrides": {"planner.nope": 1}}, ScenarioError, "planner.nope"),
        ({"model": "nosuchplane"}, ScenarioError, "unknown model"),
    ],
)
def test_bad_arguments_are_clear_errors(kwargs, error, match):
    with warnings.catch_warnings(), pytest.raises(error, match=match):
        warnings.simplefilter("ignore", UserWarning)  # make()'s own warning of an unknown render mode
        gymnasium.make("flowtrack/Track-v0", **kwargs)


def flight_threads():
    return [t for t in threading.enumerate() if t.name == "flowtrack-gym-flight"]


def test_reset_and_close_mid_episode_end_the_flight_thread():
    before = set(flight_threads())
    env = make(duration_s=30.0)
    env.reset(seed=0)
    env.step(np.zeros(3))
    first = set(flight_threads()) - before
    assert len(first) == 1
    env.reset(seed=1)  # the first episode's run is stopped, its thread joined
    second = set(flight_threads()) - before
    assert len(second) == 1 and second != first and not any(t.is_alive() for t in first)
    env.close()
    assert not set(flight_threads()) - before


def test_bad_actions_are_clear_errors():
    env = make(duration_s=1.0)
    with pytest.raises(RuntimeError, match="before reset"):
        env.unwrapped.step(np.zeros(3))
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        env.unwrapped.step(np.zeros(2))
    with pytest.raises(ValueError, match="finite"):
        env.unwrapped.step(np.array([0.0, math.nan, 0.0]))
    env.close()
