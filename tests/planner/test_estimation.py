"""TargetTracker (planner/estimation/tracker.py): oracle, exactness, Jacobian, CT vs CV, irregular fixes."""

from __future__ import annotations

import doctest
import math

import numpy as np
import pytest

import flowtrack.planner.estimation.tracker as estimation_module
from flowtrack.planner.estimation.models import ct_jacobian, ct_transition, process_noise
from flowtrack.planner.estimation.tracker import SERIES_THRESHOLD, TargetTracker
from flowtrack.planner.types import Fix, MotionModel

CV = MotionModel.CONSTANT_VELOCITY
CT = MotionModel.COORDINATED_TURN

ORACLE_TOL = 1e-9  # acceptance: CV EKF equals a hand-written linear KF to 1e-9
NOISELESS_TOL_M = 1e-6  # fix noise floored at 0.1 m; a CV track is still exact to rounding
JACOBIAN_REL_TOL = 1e-6  # central differences with h = 1e-6 relative: error O(h²) + rounding


def test_docstring_examples_run():
    result = doctest.testmod(estimation_module)
    assert result.failed == 0 and result.attempted > 0


def irregular_times(rng, n, t0=0.0):
    return t0 + np.cumsum(rng.uniform(0.02, 0.6, n))


def hand_kf(fixes, sigma_r, sigma_a, v0_sigma):
    """Plain linear KF, numpy only: continuous white-noise acceleration, q = σ_a² · 1 s."""
    x = np.zeros(6)
    x[:3] = fixes[0].position_m
    P = np.diag([sigma_r**2] * 3 + [v0_sigma**2] * 3)
    H = np.hstack([np.eye(3), np.zeros((3, 3))])
    R = sigma_r**2 * np.eye(3)
    t = fixes[0].time_s
    q = sigma_a**2
    out = []
    for fix in fixes[1:]:
        T = fix.time_s - t
        t = fix.time_s
        F = np.block([[np.eye(3), T * np.eye(3)], [np.zeros((3, 3)), np.eye(3)]])
        Q = q * np.block([[T**3 / 3 * np.eye(3), T**2 / 2 * np.eye(3)], [T**2 / 2 * np.eye(3), T * np.eye(3)]])
        x = F @ x
        P = F @ P @ F.T + Q
        S = H @ P @ H.T + R
        K = P @ H.T @ np.linalg.inv(S)
        y = np.asarray(fix.position_m) - H @ x
        x = x + K @ y
        P = (np.eye(6) - K @ H) @ P
        out.append((x.copy(), P.copy(), y))
    return out


def test_cv_matches_hand_written_kalman_filter():
    rng = np.random.default_rng(3)
    times = irregular_times(rng, 200)
    truth = np.column_stack([4 * times, 10 * np.sin(0.2 * times), 0.5 * times])
    fixes = [Fix(float(t), tuple(p + rng.normal(0, 3.0, 3))) for t, p in zip(times, truth)]
    trk = TargetTracker(CV, fix_noise_m=3.0, accel_noise_mps2=0.7)
    oracle = hand_kf(fixes, 3.0, 0.7, 10.0)
    assert trk.update(fixes[0]) is None
    for fix, (x, P, y) in zip(fixes[1:], oracle):
        diag = trk.update(fix)
        np.testing.assert_allclose(trk.state, x, rtol=0, atol=ORACLE_TOL)
        np.testing.assert_allclose(trk.covariance, P, rtol=0, atol=ORACLE_TOL)
        np.testing.assert_allclose(diag.innovation_m, y, rtol=0, atol=ORACLE_TOL)
        assert diag.nis == pytest.approx(diag.mahalanobis**2, rel=1e-12)


def test_cv_prediction_exact_in_noiseless_limit():
    p0, v = np.array([100.0, -50.0, 0.0]), np.array([7.0, -3.0, 0.0])
    times = np.arange(0.0, 10.0, 0.1)
    # a vague velocity prior: the default (σ 10 m/s around 0) would bias v by ~1e-6 m/s here
    trk = TargetTracker(CV, fix_noise_m=0.0, accel_noise_mps2=0.0, ground_target=True, initial_speed_sigma_mps=1e3)
    for t in times:
        trk.update(Fix(float(t), tuple(p0 + v * t)))
    est = trk.estimate_at(15.0)
    assert est.position_m == pytest.approx(tuple(p0 + v * 15.0), abs=NOISELESS_TOL_M)
    assert est.velocity_mps == pytest.approx(tuple(v), abs=NOISELESS_TOL_M)
    pos, vel = trk.predict_path(trk.time_s, 20, 0.5)
    expect = p0 + v * (trk.time_s + 0.5 * np.arange(1, 21))[:, None]
    np.testing.assert_allclose(pos, expect, atol=NOISELESS_TOL_M)
    np.testing.assert_allclose(vel, np.tile(v, (20, 1)), atol=NOISELESS_TOL_M)


def test_ct_prediction_exact_in_noiseless_limit_on_a_circle():
    """A target on a constant-rate circle is predicted exactly by the CT model."""
    omega, speed, radius = 0.15, 8.0, 8.0 / 0.15
    times = np.arange(0.0, 30.0, 0.1)

    def circle(t):
        return np.array([radius * math.sin(omega * t), radius * (1 - math.cos(omega * t)), 0.0])

    trk = TargetTracker(CT, fix_noise_m=0.0, accel_noise_mps2=0.0, ground_target=True, turn_rate_noise_rad_s2=0.0)
    for t in times:
        trk.update(Fix(float(t), tuple(circle(t))))
    est = trk.estimate_at(trk.time_s)
    assert est.turn_rate_rad_s == pytest.approx(omega, abs=1e-5)
    # the filter's own speed estimate, against the circle's 8 m/s
    assert math.hypot(est.velocity_mps[0], est.velocity_mps[1]) == pytest.approx(speed, rel=1e-3)
    pos, _ = trk.predict_path(trk.time_s, 10, 1.0)
    expect = np.array([circle(trk.time_s + j) for j in range(1, 11)])
    # residual comes from the filter's estimate of ω and v after 30 s, not from the model
    np.testing.assert_allclose(pos, expect, atol=0.05)


@pytest.mark.parametrize("omega", [0.3, -0.2, 1e-3, 1e-9, 0.0, SERIES_THRESHOLD / 2.0])
def test_ct_jacobian_matches_finite_differences(omega):
    x = np.array([10.0, -20.0, 5.0, 6.0, -4.0, 0.5, omega])
    for dt in (0.1, 1.0, 3.0):
        F = ct_jacobian(x, dt)
        num = np.empty((7, 7))
        for j in range(7):
            h = 1e-6 * max(1.0, abs(x[j]))
            xp, xm = x.copy(), x.copy()
            xp[j] += h
            xm[j] -= h
            num[:, j] = (ct_transition(xp, dt) - ct_transition(xm, dt)) / (2 * h)
        np.testing.assert_allclose(F, num, rtol=JACOBIAN_REL_TOL, atol=JACOBIAN_REL_TOL)


def test_ct_series_is_continuous_across_threshold():
    """No jump where the coefficients switch from series to closed form (ω → 0 handling)."""
    dt = 1.0
    for eps in (1e-12, 1e-9):
        lo = np.array([0, 0, 0, 5.0, 2.0, 0, SERIES_THRESHOLD * (1 - eps)])
        hi = lo.copy()
        hi[6] = SERIES_THRESHOLD * (1 + eps)
        np.testing.assert_allclose(ct_transition(lo, dt), ct_transition(hi, dt), atol=1e-10)
        np.testing.assert_allclose(ct_jacobian(lo, dt), ct_jacobian(hi, dt), atol=1e-10)
    # ω = 0 reduces CT exactly to CV
    x = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 0.0])
    assert ct_transition(x, 2.0)[:6] == pytest.approx([9.0, 12.0, 15.0, 4.0, 5.0, 6.0])


def turning_target(rng, duration_s=240.0, rate_hz=5.0):
    """Ground vehicle at 10 m/s alternating straight legs and ±0.2 rad/s turns."""
    dt = 0.01
    n = int(duration_s / dt)
    t = np.arange(n) * dt
    omega = np.where((t // 20) % 3 == 1, 0.2, np.where((t // 20) % 3 == 2, -0.15, 0.0))
    heading = np.cumsum(omega) * dt
    vel = 10.0 * np.column_stack([np.cos(heading), np.sin(heading), np.zeros(n)])
    pos = np.cumsum(vel, axis=0) * dt
    every = int(round(1.0 / (rate_hz * dt)))
    jitter = rng.integers(-every // 3, every // 3 + 1, n // every)
    idx = np.clip(np.arange(n // every) * every + jitter, 0, n - 1)
    idx = np.unique(idx)
    return t, pos, idx


def prediction_errors(model, rng_seed=7, lead_s=2.0, sigma_a=0.5):
    rng = np.random.default_rng(rng_seed)
    t, pos, idx = turning_target(rng)
    noise = rng.normal(0.0, 2.0, (len(idx), 3))
    trk = TargetTracker(model, fix_noise_m=2.0, accel_noise_mps2=sigma_a, ground_target=True)
    lead_idx = int(round(lead_s / 0.01))
    errors = []
    for k, i in enumerate(idx):
        trk.update(Fix(float(t[i]), tuple(pos[i] + noise[k])))
        if t[i] > 20.0 and i + lead_idx < len(t):  # after the first straight leg settles
            p, _ = trk.predict_path(t[i], 1, lead_s)
            errors.append(np.linalg.norm(p[0] - pos[i + lead_idx]))
    return np.array(errors)


def test_ct_beats_cv_on_turning_target():
    cv = prediction_errors(CV)
    ct = prediction_errors(CT)
    rms_cv, rms_ct = math.sqrt(np.mean(cv**2)), math.sqrt(np.mean(ct**2))
    p95_cv, p95_ct = np.percentile(cv, 95), np.percentile(ct, 95)
    print(f"2 s-ahead error  CV: RMS {rms_cv:.2f} m, p95 {p95_cv:.2f} m;  CT: RMS {rms_ct:.2f} m, p95 {p95_ct:.2f} m")
    assert rms_ct < rms_cv
    assert p95_ct < p95_cv


def test_irregular_fixes_and_step_split_invariance():
    """CV with continuous noise: one long prediction equals the same interval in pieces."""
    rng = np.random.default_rng(5)
    times = irregular_times(rng, 40)
    fixes = [Fix(float(t), tuple(rng.normal(0, 5, 3) + [3 * t, 0, 0])) for t in times]
    a = TargetTracker(CV, 5.0, 0.8)
    for f in fixes:
        a.update(f)
    x_direct, P_direct = a._propagate(a.state, a.covariance, 7.3)
    x_split, P_split = a.state, a.covariance
    for piece in (0.1, 2.2, 5.0):
        x_split, P_split = a._propagate(x_split, P_split, piece)
    np.testing.assert_allclose(x_split, x_direct, atol=1e-9)
    np.testing.assert_allclose(P_split, P_direct, atol=1e-9)
    # estimate_at does not mutate, and a later fix at that time starts from the same prior
    before = (a.state.copy(), a.covariance.copy(), a.time_s)
    est = a.estimate_at(a.time_s + 7.3)
    assert np.array_equal(a.state, before[0]) and np.array_equal(a.covariance, before[1])
    assert a.time_s == before[2]
    np.testing.assert_allclose(est.position_m, x_direct[:3], atol=1e-12)
    np.testing.assert_allclose(est.position_cov_m2, P_direct[:3, :3], atol=1e-12)


@pytest.mark.parametrize("model", [CV, CT])
def test_irregular_fixes_track_and_nis_is_consistent(model):
    """Jittered fix intervals (0.02-0.6 s): the filter tracks, and mean NIS is near 3 (χ², 3 dof)."""
    rng = np.random.default_rng(11)
    times = irregular_times(rng, 600)
    truth = np.column_stack([6 * times, -2 * times, np.zeros_like(times)])
    trk = TargetTracker(model, fix_noise_m=4.0, accel_noise_mps2=0.3, ground_target=True)
    nis = []
    for t, p in zip(times, truth):
        d = trk.update(Fix(float(t), tuple(p + rng.normal(0, 4.0, 3))))
        if d is not None:
            nis.append(d.nis)
    est = trk.estimate_at(times[-1])
    assert np.linalg.norm(np.subtract(est.position_m, truth[-1])) < 3 * 4.0
    assert np.linalg.norm(np.subtract(est.velocity_mps, (6, -2, 0))) < 1.0
    # 599 NIS samples of a χ²(3): mean 3 with std ~0.1; a broad band still catches a wrong R/Q
    assert 2.4 < np.mean(nis[50:]) < 3.6


def test_same_time_and_stale_fixes():
    trk = TargetTracker(CV, 5.0, 0.5)
    trk.update(Fix(1.0, (0.0, 0.0, 0.0)))
    assert trk.update(Fix(1.0, (1.0, 0.0, 0.0))) is not None  # same time: update only
    assert trk.time_s == 1.0
    state = trk.state
    assert trk.update(Fix(0.5, (50.0, 0.0, 0.0))) is None  # older than the filter: rejected
    assert trk.rejected_fixes == 1
    assert np.array_equal(trk.state, state)


def test_predict_path_shapes_and_start_row():
    trk = TargetTracker(CT, 2.0, 0.5)
    trk.update(Fix(0.0, (0.0, 0.0, 0.0)))
    trk.update(Fix(0.5, (4.0, 1.0, 0.0)))
    pos, vel = trk.predict_path(1.0, 12, 0.5)
    assert pos.shape == (12, 3) and vel.shape == (12, 3)
    pos0, _ = trk.predict_path(1.0, 12, 0.5, include_start=True)
    assert pos0.shape == (13, 3)
    np.testing.assert_allclose(pos0[1:], pos, atol=1e-12)
    np.testing.assert_allclose(pos0[0], trk.estimate_at(1.0).position_m, atol=1e-12)
    np.testing.assert_allclose(pos[-1], trk.estimate_at(7.0).position_m, atol=1e-9)


def test_no_estimate_before_first_fix():
    trk = TargetTracker(CV, 5.0, 0.5)
    assert not trk.initialized
    with pytest.raises(RuntimeError, match="no fix yet"):
        trk.estimate_at(0.0)


def test_fix_noise_floor_and_ground_prior():
    trk = TargetTracker(CV, 0.0, 0.5, ground_target=True)
    trk.update(Fix(0.0, (0.0, 0.0, 0.0)))
    np.testing.assert_allclose(np.diag(trk.covariance), [0.01, 0.01, 0.01, 100.0, 100.0, 0.01])


def test_process_noise_ct_has_turn_rate_term():
    Q = process_noise(2.0, np.array([1.0, 1.0, 1.0]), 0.04)
    assert Q.shape == (7, 7) and Q[6, 6] == pytest.approx(0.08)
    assert Q[0, 3] == pytest.approx(2.0) and Q[0, 0] == pytest.approx(8.0 / 3.0)


@pytest.mark.parametrize("reference", [False, True], ids=["kernel", "filterpy"])
@pytest.mark.parametrize("turn", [1.0, -1.0], ids=["counter-clockwise", "clockwise"])
def test_turn_rate_is_clamped(turn, reference):
    """A 0.3 rad/s turn either way, the clamp at 0.1 rad/s: ω ends at +0.1 (left) or -0.1 (right)."""
    omega, radius = 0.3, 30.0
    trk = TargetTracker(
        CT, fix_noise_m=0.5, accel_noise_mps2=0.5, ground_target=True, max_turn_rate_rad_s=0.1, reference=reference
    )
    for t in np.arange(0.0, 20.0, 0.1):
        trk.update(Fix(float(t), (radius * math.sin(omega * t), turn * radius * (1 - math.cos(omega * t)), 0.0)))
        assert abs(trk.state[6]) <= 0.1
    assert trk.state[6] == pytest.approx(0.1 * turn)


def test_long_gap_ct_prediction_is_split():
    """A 10 s gap is predicted in CT_MAX_STEP_S pieces: the same as predicting it step by step."""
    trk = TargetTracker(CT, 2.0, 0.5)
    trk.update(Fix(0.0, (0.0, 0.0, 0.0)))
    trk.update(Fix(1.0, (8.0, 1.0, 0.0)))
    trk.update(Fix(2.0, (15.0, 4.0, 0.0)))
    x_gap, P_gap = trk._propagate(trk.state, trk.covariance, 10.0)
    x, P = trk.state, trk.covariance
    for _ in range(10):
        x, P = trk._propagate(x, P, 1.0)
    np.testing.assert_allclose(x_gap, x, atol=1e-9)
    np.testing.assert_allclose(P_gap, P, atol=1e-9)


def test_estimate_at_is_kept_only_while_time_and_filter_are_the_same():
    """Repeated estimate_at at one time returns the same estimate; a new fix or another time
    gives a fresh prediction equal to one from an untouched tracker."""
    a = TargetTracker(MotionModel.COORDINATED_TURN, 2.0, 0.5)
    b = TargetTracker(MotionModel.COORDINATED_TURN, 2.0, 0.5)
    for k in range(20):
        fix = Fix(0.2 * k, (3.0 * k, 0.1 * k * k, 0.0))
        a.update(fix)
        b.update(fix)
        e1 = a.estimate_at(0.2 * k + 0.05)
        assert a.estimate_at(0.2 * k + 0.05) is e1
        e2 = b.estimate_at(0.2 * k + 0.05)
        assert e1.position_m == e2.position_m and e1.velocity_mps == e2.velocity_mps
        np.testing.assert_array_equal(e1.position_cov_m2, e2.position_cov_m2)
    assert a.estimate_at(5.0).time_s == 5.0
