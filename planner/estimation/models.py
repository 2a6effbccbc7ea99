"""The tracker's motion models and process noise, over an interval T (s) (docs/method.md §2).

The state ordering is :mod:`flowtrack.planner.estimation.tracker`'s (X = [x, y, z, vx, vy, vz]
for CV, with ω appended for CT).  These numpy forms are what filterpy's reference filter runs
(``TargetTracker(..., reference=True)``); flowtrack.planner.estimation.ekf_kernel runs the same
formulas in place.

- **CV**: X' = F X with F = [[I3, T I3], [0, I3]]; exact, so the EKF is the linear KF.
- **CT** (docs/method.md §2, coordinated turn with ω estimated): with a = ωT,
  x' = x + vx S - vy C,  y' = y + vx C + vy S,  vx' = vx cos a - vy sin a,
  vy' = vx sin a + vy cos a,  z' = z + vz T,  vz' = vz,  ω' = ω,
  where S = sin(a)/ω = T·sin(a)/a and C = (1 - cos a)/ω = T·(1 - cos a)/a.  F is the
  Jacobian ∂X'/∂X evaluated at the prior state; it is set before every filterpy predict, and
  ``predict_x`` is overridden with the non-linear X'.  sin(a)/a, (1 - cos a)/a and their
  derivatives switch to Taylor series for |a| < ``ekf_kernel.SERIES_THRESHOLD`` so ω → 0 is exact
  and division-free (CT then reduces to CV).

Process noise.  Continuous white-noise acceleration per axis, Q_axis = q [[T³/3, T²/2],
[T²/2, T]] with q = σ_a² · (1 s) (m²/s³): the velocity random-walks by σ_a m/s RMS per second
whatever the fix rate.  The continuous form is used instead of filterpy's piecewise-constant
``Q_discrete_white_noise`` because fixes arrive at irregular times: with it, predicting over
T1 then T2 gives the same covariance as predicting over T1 + T2 (tested), so the estimate does
not depend on how an interval is split.  CT adds a turn-rate random walk q_ω T, q_ω =
σ_ω² · (1 s).
"""

from __future__ import annotations

import math

import numpy as np

from flowtrack.planner.estimation import ekf_kernel

__all__ = ["ct_transition", "ct_jacobian", "cv_transition", "cv_jacobian", "process_noise"]

_turn_terms = ekf_kernel.turn_terms  # sin(a)/a, (1 - cos a)/a and their a-derivatives


def ct_transition(x: np.ndarray, dt_s: float) -> np.ndarray:
    """Coordinated-turn transition f(X) over ``dt_s`` for a 7-state X (ordering in
    flowtrack.planner.estimation.tracker)."""
    px, py, pz, vx, vy, vz, w = x
    a = w * dt_s
    sa, ca, _, _ = _turn_terms(a)
    S, C = dt_s * sa, dt_s * ca
    sin_a, cos_a = math.sin(a), math.cos(a)
    return np.array(
        [
            px + vx * S - vy * C,
            py + vx * C + vy * S,
            pz + vz * dt_s,
            vx * cos_a - vy * sin_a,
            vx * sin_a + vy * cos_a,
            vz,
            w,
        ]
    )


def ct_jacobian(x: np.ndarray, dt_s: float) -> np.ndarray:
    """∂f/∂X (7, 7) of :func:`ct_transition` at X."""
    _, _, _, vx, vy, _, w = x
    T = dt_s
    a = w * T
    sa, ca, dsa, dca = _turn_terms(a)
    S, C = T * sa, T * ca
    S_w, C_w = T * T * dsa, T * T * dca  # d/dω of S and C
    sin_a, cos_a = math.sin(a), math.cos(a)
    F = np.eye(7)
    F[0, 3], F[0, 4], F[0, 6] = S, -C, vx * S_w - vy * C_w
    F[1, 3], F[1, 4], F[1, 6] = C, S, vx * C_w + vy * S_w
    F[2, 5] = T
    F[3, 3], F[3, 4], F[3, 6] = cos_a, -sin_a, T * (-vx * sin_a - vy * cos_a)
    F[4, 3], F[4, 4], F[4, 6] = sin_a, cos_a, T * (vx * cos_a - vy * sin_a)
    return F


def cv_jacobian(dt_s: float) -> np.ndarray:
    """F (6, 6) of the constant-velocity model over ``dt_s`` (exact: the model is linear)."""
    F = np.eye(6)
    F[0, 3] = F[1, 4] = F[2, 5] = dt_s
    return F


def cv_transition(x: np.ndarray, dt_s: float) -> np.ndarray:
    """Constant-velocity transition F X over ``dt_s`` for a 6-state X."""
    return cv_jacobian(dt_s) @ x


def process_noise(dt_s: float, accel_psd: np.ndarray, turn_rate_psd: float | None) -> np.ndarray:
    """Continuous white-noise Q over ``dt_s``.

    ``accel_psd`` (3,) q per axis (m²/s³); ``turn_rate_psd`` q_ω (rad²/s³) adds a 7th state.
    """
    T = dt_s
    n = 6 if turn_rate_psd is None else 7
    Q = np.zeros((n, n))
    for i in range(3):
        q = accel_psd[i]
        Q[i, i] = q * T**3 / 3.0
        Q[i, i + 3] = Q[i + 3, i] = q * T**2 / 2.0
        Q[i + 3, i + 3] = q * T
    if turn_rate_psd is not None:
        Q[6, 6] = turn_rate_psd * T
    return Q
