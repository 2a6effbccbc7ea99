"""Target and threat estimation: an extended Kalman filter on irregular position fixes.

One :class:`TargetTracker` follows one moving body (the target, or one moving obstacle) from
noisy ENU position fixes and predicts it over the planning horizon (docs/method.md §2).  The
filter is filterpy's :class:`~filterpy.kalman.ExtendedKalmanFilter` algorithm run in place on
preallocated arrays (flowtrack.planner.estimation.ekf_kernel: no allocation per fix); filterpy itself,
with the same models, is the reference (``reference=True``; tests: equal to 1e-9).

State vector (the one place its ordering is written)::

    X = [x, y, z, vx, vy, vz]          MotionModel.CONSTANT_VELOCITY   (6 states)
    X = [x, y, z, vx, vy, vz, ω]       MotionModel.COORDINATED_TURN    (7 states)

x, y, z: position, ENU, m; vx, vy, vz: velocity, ENU, m/s; ω: horizontal turn rate, rad/s,
positive counter-clockwise.  Measurement Z = [x, y, z] (m), h(X) = H X with H = [I3 0].

Motion models (CV: exact, so the EKF is the linear KF; CT: coordinated turn with ω estimated)
and the process noise (continuous white-noise acceleration, so the estimate does not depend on
how an interval is split): flowtrack.planner.estimation.models, formulas there.  A ground
target (``ground_target=True``) gets σ_a,z = ``GROUND_VERTICAL_NOISE_FRACTION`` σ_a and a tight
prior on vz, because it moves on the ground.

Initialisation (first fix).  Position = the fix, P_pos = R: the exact posterior of one fix
under a flat prior (a fixed 100 m² would be wrong whenever the fix noise is not 10 m).
Velocity = 0 with σ = ``initial_speed_sigma_mps`` (10 m/s, a ground vehicle's speed, so the
prior neither pins the velocity at zero nor lets the first two noisy fixes set it alone).  No
two-point differencing: the filter with this prior is the same estimator, without a special case.
ω = 0 with σ = ``initial_turn_rate_sigma_rad_s``.

Fix times.  :meth:`TargetTracker.update` predicts from the last fix to the fix's own time, then
updates.  A fix at the same time as the filter is an update without prediction; a fix older
than the filter time is rejected (counted in ``rejected_fixes``): out-of-sequence measurements
are not retrodicted.  CT predictions over long gaps are split into steps of at most
``CT_MAX_STEP_S`` so that the covariance's linearisation stays local.

Symbols
-------
=====  ===================================================  ===========
name   meaning                                              unit
=====  ===================================================  ===========
x, P   state estimate (see ordering above) and covariance   SI
F      state transition Jacobian ∂X'/∂X                     --
Q      process noise covariance over T                      SI
H      measurement matrix [I3 0]                            --
R      fix noise covariance, fix_noise_m² I3                m²
T      prediction interval                                  s
σ_a    accel_noise_mps2, white-noise acceleration           m/s² (per √s)
σ_ω    turn_rate_noise_rad_s2, turn-rate random walk        rad/s² (per √s)
y, S   innovation Z - H x⁻ and its covariance H P⁻ Hᵀ + R   m, m²
NIS    yᵀ S⁻¹ y, χ²(3 dof) when the filter is consistent    --
=====  ===================================================  ===========
"""

from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from flowtrack.planner.estimation import ekf_kernel
from flowtrack.planner.estimation.estimate import TargetEstimate, UpdateDiagnostics
from flowtrack.planner.estimation.models import (
    ct_jacobian,
    ct_transition,
    cv_jacobian,
    cv_transition,
    process_noise,
)
from flowtrack.planner.types import Fix, MotionModel

__all__ = [
    "FIX_NOISE_FLOOR_M",
    "GROUND_VERTICAL_NOISE_FRACTION",
    "SERIES_THRESHOLD",
    "CT_MAX_STEP_S",
    "TargetEstimate",
    "UpdateDiagnostics",
    "TargetTracker",
]

FIX_NOISE_FLOOR_M = 0.1
"""R is built from max(fix_noise_m, this) so that S stays invertible for a perfect sensor."""

GROUND_VERTICAL_NOISE_FRACTION = 0.01
"""σ_a,z / σ_a for a ground target: its height follows the terrain, not a manoeuvre."""

GROUND_VERTICAL_SPEED_SIGMA_MPS = 0.1
"""Prior σ of vz for a ground target."""

SERIES_THRESHOLD = ekf_kernel.SERIES_THRESHOLD
"""|ωT| below which the CT coefficients use Taylor series (truncation < 3e-16 relative)."""

CT_MAX_STEP_S = 1.0
"""Longest single CT prediction step; longer intervals are split (the CV step is exact)."""

_STALE_FIX_TOLERANCE_S = 1e-9  # fixes this much older than the filter count as simultaneous

_H6 = np.hstack([np.eye(3), np.zeros((3, 3))])
_H7 = np.hstack([np.eye(3), np.zeros((3, 4))])


class _ModelEkf(ExtendedKalmanFilter):
    """filterpy EKF whose state prediction is the tracker's (possibly non-linear) model."""

    x: np.ndarray  # the state, filterpy's attribute (filterpy has no annotations)

    def __init__(self, dim_x: int, transition):
        super().__init__(dim_x=dim_x, dim_z=3)
        self._transition = transition
        self.dt_s = 0.0

    def predict_x(self, u=0):
        self.x = self._transition(self.x, self.dt_s)


class TargetTracker:
    """EKF tracker of one body from irregular ENU position fixes (docs/method.md §2).

    Parameters
    ----------
    model : process model (CV: 6 states; CT: 7 states with the turn rate ω).
    fix_noise_m : per-axis fix noise σ (m); R = max(σ, 0.1 m)² I3.
    accel_noise_mps2 : σ_a, white-noise acceleration (m/s² per √s).
    ground_target : the body moves on the ground (tiny vertical noise and vz prior).
    turn_rate_noise_rad_s2 : σ_ω, turn-rate random walk of the CT model.
    initial_speed_sigma_mps : prior σ of each velocity component at the first fix.
    initial_turn_rate_sigma_rad_s : prior σ of ω at the first fix (CT).
    max_turn_rate_rad_s : |ω| is clamped to this after each update (CT): ω is unobservable
        while the body is (nearly) still, and its random walk must not grow without bound.
    reference : run filterpy's ExtendedKalmanFilter (the reference the in-place filter is
        tested against) instead of flowtrack.planner.estimation.ekf_kernel.

    Examples
    --------
    >>> from flowtrack.planner.types import Fix, MotionModel
    >>> trk = TargetTracker(MotionModel.CONSTANT_VELOCITY, fix_noise_m=1.0, accel_noise_mps2=0.5)
    >>> for k in range(50):
    ...     _ = trk.update(Fix(0.2 * k, (3.0 * 0.2 * k, 0.0, 0.0)))
    >>> est = trk.estimate_at(10.0)
    >>> round(est.position_m[0]), round(est.velocity_mps[0])
    (30, 3)
    """

    def __init__(
        self,
        model: MotionModel,
        fix_noise_m: float,
        accel_noise_mps2: float,
        ground_target: bool = False,
        *,
        turn_rate_noise_rad_s2: float = 0.05,
        initial_speed_sigma_mps: float = 10.0,
        initial_turn_rate_sigma_rad_s: float = 0.2,
        max_turn_rate_rad_s: float = 1.0,
        reference: bool = False,
    ):
        self.model = model
        self.ground_target = ground_target
        self.fix_noise_m = max(float(fix_noise_m), FIX_NOISE_FLOOR_M)
        sigma_a = float(accel_noise_mps2)
        sigma_az = sigma_a * GROUND_VERTICAL_NOISE_FRACTION if ground_target else sigma_a
        self._accel_psd = np.array([sigma_a**2, sigma_a**2, sigma_az**2])  # × 1 s, see module doc
        self._initial_speed_sigma_mps = float(initial_speed_sigma_mps)
        self._max_turn_rate_rad_s = float(max_turn_rate_rad_s)
        if model is MotionModel.COORDINATED_TURN:
            self._dim_x = 7
            self._turn_rate_psd: float | None = float(turn_rate_noise_rad_s2) ** 2
            self._initial_turn_rate_sigma = float(initial_turn_rate_sigma_rad_s)
            self._H = _H7
            self._max_step_s = CT_MAX_STEP_S
            transition = ct_transition
        elif model is MotionModel.CONSTANT_VELOCITY:
            self._dim_x = 6
            self._turn_rate_psd = None
            self._H = _H6
            self._max_step_s = math.inf  # F is exact: one step is the same as many
            transition = cv_transition
        else:
            raise ValueError(f"unknown motion model {model!r}")
        self._transition = transition
        n = self._dim_x
        self._ct = n == 7
        self._turn_psd = 0.0 if self._turn_rate_psd is None else self._turn_rate_psd
        self._R = np.eye(3) * self.fix_noise_m**2
        self._ekf = None
        if reference:
            self._ekf = _ModelEkf(n, transition)
            self._ekf.x = np.zeros(n)
            self._ekf.R = self._R.copy()
            self._hjacobian = lambda x: self._H
            self._hx = lambda x: self._H @ x
        # The filter (x, P), a predicted copy (xe, Pe) and every scratch array, made once.
        self._x, self._xe, self._xs = np.zeros(n), np.zeros(n), np.zeros(n)
        self._P, self._Pe, self._F, self._A, self._AP = (np.zeros((n, n)) for _ in range(5))
        self._y, self._z = np.zeros(3), np.zeros(3)
        self._S, self._SI, self._K = np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((n, 3))
        self.time_s: float | None = None
        self.diagnostics: UpdateDiagnostics | None = None
        self.updates = 0
        self.rejected_fixes = 0
        self._memo: tuple | None = None

    # -- model pieces shared by the filter and the side-effect-free prediction ------------
    def _jacobian(self, x: np.ndarray, dt_s: float) -> np.ndarray:
        if self._dim_x == 7:
            return ct_jacobian(x, dt_s)
        return cv_jacobian(dt_s)

    def _steps(self, dt_s: float) -> list[float]:
        if dt_s <= self._max_step_s:
            return [dt_s]
        n = math.ceil(dt_s / self._max_step_s)
        return [dt_s / n] * n

    def _propagate(self, x: np.ndarray, P: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(x, P) predicted over ``dt_s`` without touching the filter.

        Backwards (dt_s < 0): the mean is run back through the model and P is transported
        without process noise (there is no retrodiction of the noise).
        """
        if self._ekf is None:
            xe, Pe = self._xe, self._Pe
            xe[:] = x
            Pe[:] = P
            for step in [dt_s] if dt_s < 0.0 else self._steps(dt_s):
                ekf_kernel.predict(
                    xe, Pe, step, self._ct, self._accel_psd, self._turn_psd, self._F, self._A, self._xs, dt_s >= 0.0
                )
            return xe, Pe
        if dt_s < 0.0:
            F = self._jacobian(x, dt_s)
            return self._transition(x, dt_s), F @ P @ F.T
        for step in self._steps(dt_s):
            F = self._jacobian(x, step)
            x = self._transition(x, step)
            P = F @ P @ F.T + process_noise(step, self._accel_psd, self._turn_rate_psd)
        return x, P

    # -- public API -----------------------------------------------------------------------
    @property
    def initialized(self) -> bool:
        """True once the first fix has been received."""
        return self.time_s is not None

    @property
    def state(self) -> np.ndarray:
        """Copy of the filter state X at ``time_s`` (ordering in the module docstring)."""
        return (self._x if self._ekf is None else self._ekf.x).copy()

    @property
    def covariance(self) -> np.ndarray:
        """Copy of the filter covariance P at ``time_s``."""
        return (self._P if self._ekf is None else self._ekf.P).copy()

    def _initialize(self, fix: Fix) -> None:
        x = np.zeros(self._dim_x)
        x[:3] = fix.position_m
        var = np.empty(self._dim_x)
        var[:3] = self.fix_noise_m**2
        var[3:6] = self._initial_speed_sigma_mps**2
        if self.ground_target:
            var[5] = GROUND_VERTICAL_SPEED_SIGMA_MPS**2
        if self._dim_x == 7:
            var[6] = self._initial_turn_rate_sigma**2
        if self._ekf is None:
            self._x[:] = x
            self._P[:] = np.diag(var)
        else:
            self._ekf.x = x
            self._ekf.P = np.diag(var)
        self.time_s = float(fix.time_s)

    def update(self, fix: Fix) -> UpdateDiagnostics | None:
        """Predict to ``fix.time_s`` and update with the fix.

        Returns the innovation diagnostics (also kept in ``diagnostics``), or None when the fix
        initialised the filter or was rejected as older than the filter time.
        """
        if self.time_s is None:
            self._initialize(fix)
            return None
        dt_s = float(fix.time_s) - self.time_s
        if dt_s < -_STALE_FIX_TOLERANCE_S:
            self.rejected_fixes += 1
            return None
        if self._ekf is None:
            return self._update_in_place(fix, dt_s)
        ekf = self._ekf
        if dt_s > 0.0:
            for step in self._steps(dt_s):
                ekf.F = self._jacobian(ekf.x, step)  # Jacobian at the prior state, then f
                ekf.Q = process_noise(step, self._accel_psd, self._turn_rate_psd)
                ekf.dt_s = step
                ekf.predict()
            self.time_s = float(fix.time_s)
        ekf.update(np.asarray(fix.position_m, dtype=float), self._hjacobian, self._hx)
        if self._dim_x == 7:
            lim = self._max_turn_rate_rad_s
            ekf.x[6] = min(max(ekf.x[6], -lim), lim)
        y = ekf.y.copy()
        nis = float(y @ ekf.SI @ y)
        self.diagnostics = UpdateDiagnostics(self.time_s, y, ekf.S.copy(), math.sqrt(nis), nis)
        self.updates += 1
        return self.diagnostics

    def _update_in_place(self, fix: Fix, dt_s: float) -> UpdateDiagnostics:
        x, P = self._x, self._P
        if dt_s > 0.0:
            for step in self._steps(dt_s):
                ekf_kernel.predict(
                    x, P, step, self._ct, self._accel_psd, self._turn_psd, self._F, self._A, self._xs, True
                )
            self.time_s = float(fix.time_s)
        self._z[:] = fix.position_m
        nis = ekf_kernel.update(x, P, self._z, self._R, self._y, self._S, self._SI, self._K, self._A, self._AP)
        if self._ct:
            lim = self._max_turn_rate_rad_s
            x[6] = min(max(x[6], -lim), lim)
        self.diagnostics = UpdateDiagnostics(self._fix_time(), self._y.copy(), self._S.copy(), math.sqrt(nis), nis)
        self.updates += 1
        return self.diagnostics

    def _fix_time(self) -> float:
        """``time_s``, the filter's time (s), once it has a fix."""
        if self.time_s is None:
            raise RuntimeError("TargetTracker has no fix yet: call update() first")
        return self.time_s

    def estimate_at(self, time_s: float) -> TargetEstimate:
        """The estimate predicted to ``time_s`` (s); the filter itself is not changed."""
        fix_time_s = self._fix_time()
        # The planner asks for the same time several times a cycle (guidance, optimiser, guard):
        # the prediction is a pure function of (time, filter state), so it is kept once made.
        key = (float(time_s), fix_time_s, self.updates)
        if self._memo is not None and self._memo[0] == key:
            return self._memo[1]
        x0, P0 = (self._x, self._P) if self._ekf is None else (self._ekf.x, self._ekf.P)
        x, P = self._propagate(x0, P0, float(time_s) - fix_time_s)
        v = x.tolist()  # the state's values as Python floats, in one call
        est = TargetEstimate(
            float(time_s),
            (v[0], v[1], v[2]),
            (v[3], v[4], v[5]),
            P[:3, :3].copy(),
            P[3:6, 3:6].copy(),
            v[6] if self._dim_x == 7 else 0.0,
        )
        self._memo = (key, est)
        return est

    def predict_path(
        self, time_s: float, horizon_steps: int, step_s: float, include_start: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """Mean positions and velocities over the planning horizon (no mutation).

        Row j (j = 0..N-1) is the prediction at ``time_s + (j + 1)·step_s``, i.e. X̂_{k+j|k}
        for j = 1..N (docs/method.md §2).  With ``include_start`` an extra first row holds the
        estimate at ``time_s`` itself, so the arrays have N + 1 rows.

        Returns
        -------
        positions : (N, 3) or (N + 1, 3), ENU, m.
        velocities : same shape, ENU, m/s.
        """
        dt0 = float(time_s) - self._fix_time()
        first = 0 if include_start else 1
        if self._ekf is None:
            pos = np.empty((horizon_steps + 1 - first, 3))
            vel = np.empty((horizon_steps + 1 - first, 3))
            ekf_kernel.predict_rows(self._x, dt0, float(step_s), first, self._ct, self._xs, pos, vel)
            return pos, vel
        x0 = self._ekf.x
        offsets = dt0 + step_s * np.arange(first, horizon_steps + 1)
        # Both models are exact for constant parameters, so each row is one jump from the
        # filter state (no accumulated stepping error, and no P: the horizon needs the mean).
        rows = np.array([self._transition(x0, float(dt))[:6] for dt in offsets])
        positions, velocities = rows[:, :3].copy(), rows[:, 3:6].copy()
        return positions, velocities


def warm_up_tracker(model: MotionModel, fix_noise_m: float, accel_noise_mps2: float) -> None:
    """Compile (or load from numba's cache) the EKF kernels of ``model``: a throwaway tracker
    through every call a flight makes (update, estimate_at, predict_path)."""
    scratch = TargetTracker(model, fix_noise_m, accel_noise_mps2)
    scratch.update(Fix(0.0, (0.0, 0.0, 0.0)))
    scratch.update(Fix(0.5, (1.0, 0.0, 0.0)))
    scratch.estimate_at(0.7)
    scratch.predict_path(0.7, 2, 0.5)
