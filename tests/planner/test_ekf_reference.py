"""The in-place EKF (planner/estimation/ekf_kernel.py) against filterpy's ExtendedKalmanFilter with the
same models (TargetTracker(reference=True)): equal to 1e-9 on random irregular fix sequences,
CV and CT, including stale fixes, simultaneous fixes and long CT gaps."""

from __future__ import annotations

import numpy as np
import pytest

from flowtrack.planner.estimation.tracker import TargetTracker
from flowtrack.planner.types import Fix, MotionModel

TOL = 1e-9


def _fixes(seed):
    rng = np.random.default_rng(seed)
    n = 80
    gaps = rng.choice([0.0, 0.05, 0.1, 0.3, 2.5], n, p=[0.05, 0.3, 0.4, 0.2, 0.05])
    times = np.cumsum(gaps)
    w = rng.uniform(-0.15, 0.15)
    r = rng.uniform(50.0, 300.0)
    pos = np.column_stack([r * np.cos(w * times), r * np.sin(w * times), 2.0 * times])
    pos += rng.normal(0.0, rng.uniform(0.5, 8.0), pos.shape)
    fixes = [Fix(float(t), tuple(float(v) for v in p)) for t, p in zip(times, pos)]
    # One out-of-sequence fix (rejected by both).
    fixes.insert(40, Fix(float(times[38]) - 1.0, fixes[40].position_m))
    return rng, fixes


def _close(a, b):
    np.testing.assert_allclose(a, b, rtol=TOL, atol=TOL * max(1.0, float(np.max(np.abs(b)))))


@pytest.mark.parametrize("model", list(MotionModel))
@pytest.mark.parametrize("ground", [False, True])
@pytest.mark.parametrize("seed", range(6))
def test_in_place_ekf_equals_filterpy(model, ground, seed):
    rng, fixes = _fixes(seed)
    noise, accel = float(rng.uniform(0.5, 6.0)), float(rng.uniform(0.1, 2.0))
    fast = TargetTracker(model, noise, accel, ground)
    ref = TargetTracker(model, noise, accel, ground, reference=True)
    for fix in fixes:
        d_fast, d_ref = fast.update(fix), ref.update(fix)
        assert (d_fast is None) == (d_ref is None)
        _close(fast.state, ref.state)
        _close(fast.covariance, ref.covariance)
        if d_ref is not None:
            _close(d_fast.innovation_m, d_ref.innovation_m)
            _close(d_fast.innovation_cov_m2, d_ref.innovation_cov_m2)
            assert d_fast.nis == pytest.approx(d_ref.nis, rel=TOL, abs=TOL)
    assert fast.rejected_fixes == ref.rejected_fixes == 1
    for dt in (0.0, 0.4, 3.7, -0.2):
        e_fast, e_ref = fast.estimate_at(fast.time_s + dt), ref.estimate_at(ref.time_s + dt)
        _close(np.array(e_fast.position_m + e_fast.velocity_mps), np.array(e_ref.position_m + e_ref.velocity_mps))
        _close(e_fast.position_cov_m2, e_ref.position_cov_m2)
        _close(e_fast.velocity_cov_m2ps2, e_ref.velocity_cov_m2ps2)
        assert e_fast.turn_rate_rad_s == pytest.approx(e_ref.turn_rate_rad_s, rel=TOL, abs=TOL)
    for include in (False, True):
        p_fast, v_fast = fast.predict_path(fast.time_s + 0.3, 30, 0.5, include_start=include)
        p_ref, v_ref = ref.predict_path(ref.time_s + 0.3, 30, 0.5, include_start=include)
        _close(p_fast, p_ref)
        _close(v_fast, v_ref)


def test_in_place_ekf_allocates_nothing_per_fix():
    """The filter arrays are the same objects after many fixes (updated in place)."""
    trk = TargetTracker(MotionModel.COORDINATED_TURN, 2.0, 0.5)
    _, fixes = _fixes(3)
    trk.update(fixes[0])
    ids = [id(a) for a in (trk._x, trk._P, trk._F, trk._S, trk._K)]
    for fix in fixes[1:]:
        trk.update(fix)
    assert [id(a) for a in (trk._x, trk._P, trk._F, trk._S, trk._K)] == ids
    assert trk.updates == len(fixes) - 2  # the first initialised, one was stale
