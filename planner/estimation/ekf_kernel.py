"""Allocation-free EKF steps of flowtrack.planner.estimation.tracker (docs/method.md §2).

The same filter as filterpy's ``ExtendedKalmanFilter`` with the tracker's models (predict:
X' = f(X), P' = F P Fᵀ + Q with F the Jacobian at the prior state; update: S = H P Hᵀ + R,
K = P Hᵀ S⁻¹, X += K y, Joseph form P = (I − K H) P (I − K H)ᵀ + K R Kᵀ), written for
H = [I3 0] and run in place on preallocated arrays: no array is created per fix.  filterpy
stays the reference (tests: equal to 1e-9 on random fix sequences, CV and CT).

State ordering and formulas: flowtrack.planner.estimation.tracker's module docstring.  ``ct`` selects
the coordinated-turn model (7 states) over constant velocity (6).
"""

from __future__ import annotations

import math

from numba import njit

SERIES_THRESHOLD = 1e-2
"""|ωT| below which the CT coefficients use Taylor series (as in flowtrack.planner.estimation.tracker)."""


@njit(cache=True)
def turn_terms(a):
    """sin(a)/a, (1 - cos a)/a and their derivatives with respect to a."""
    if abs(a) < SERIES_THRESHOLD:
        a2 = a * a
        sa = 1.0 - a2 / 6.0 + a2 * a2 / 120.0
        ca = a * (0.5 - a2 / 24.0 + a2 * a2 / 720.0)
        dsa = a * (-1.0 / 3.0 + a2 / 30.0 - a2 * a2 / 840.0)
        dca = 0.5 - a2 / 8.0 + a2 * a2 / 144.0
        return sa, ca, dsa, dca
    sin_a = math.sin(a)
    cos_a = math.cos(a)
    return (sin_a / a, (1.0 - cos_a) / a, (a * cos_a - sin_a) / (a * a), (a * sin_a - (1.0 - cos_a)) / (a * a))


@njit(cache=True)
def transition_into(x, dt, ct, out):
    """out = f(x) over ``dt`` (out may not be x)."""
    if not ct:
        for i in range(3):
            out[i] = x[i] + dt * x[i + 3]
            out[i + 3] = x[i + 3]
        return
    vx = x[3]
    vy = x[4]
    w = x[6]
    a = w * dt
    sa, ca, _, _ = turn_terms(a)
    S = dt * sa
    C = dt * ca
    sin_a = math.sin(a)
    cos_a = math.cos(a)
    out[0] = x[0] + vx * S - vy * C
    out[1] = x[1] + vx * C + vy * S
    out[2] = x[2] + x[5] * dt
    out[3] = vx * cos_a - vy * sin_a
    out[4] = vx * sin_a + vy * cos_a
    out[5] = x[5]
    out[6] = w


@njit(cache=True)
def jacobian_into(x, dt, ct, F):
    """F = ∂f/∂X at x (n, n)."""
    n = F.shape[0]
    for i in range(n):
        for j in range(n):
            F[i, j] = 1.0 if i == j else 0.0
    if not ct:
        for i in range(3):
            F[i, i + 3] = dt
        return
    vx = x[3]
    vy = x[4]
    T = dt
    a = x[6] * T
    sa, ca, dsa, dca = turn_terms(a)
    S = T * sa
    C = T * ca
    S_w = T * T * dsa
    C_w = T * T * dca
    sin_a = math.sin(a)
    cos_a = math.cos(a)
    F[0, 3] = S
    F[0, 4] = -C
    F[0, 6] = vx * S_w - vy * C_w
    F[1, 3] = C
    F[1, 4] = S
    F[1, 6] = vx * C_w + vy * S_w
    F[2, 5] = T
    F[3, 3] = cos_a
    F[3, 4] = -sin_a
    F[3, 6] = T * (-vx * sin_a - vy * cos_a)
    F[4, 3] = sin_a
    F[4, 4] = cos_a
    F[4, 6] = T * (vx * cos_a - vy * sin_a)


@njit(cache=True)
def add_process_noise(P, dt, psd, turn_psd):
    """P += Q over ``dt``: continuous white-noise acceleration ``psd`` (3,) per axis, and the
    turn-rate random walk ``turn_psd`` on the 7th state when P is 7 × 7."""
    T = dt
    for i in range(3):
        q = psd[i]
        P[i, i] += q * T**3 / 3.0
        P[i, i + 3] += q * T**2 / 2.0
        P[i + 3, i] += q * T**2 / 2.0
        P[i + 3, i + 3] += q * T
    if P.shape[0] == 7:
        P[6, 6] += turn_psd * T


@njit(cache=True)
def _fpft(F, P, tmp):
    """P = F P Fᵀ (tmp (n, n) scratch)."""
    n = P.shape[0]
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += F[i, k] * P[k, j]
            tmp[i, j] = acc
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += tmp[i, k] * F[j, k]
            P[i, j] = acc


@njit(cache=True)
def predict(x, P, dt, ct, psd, turn_psd, F, tmp, xs, noise):
    """One EKF prediction over ``dt`` in place: F at the prior x, x = f(x), P = F P Fᵀ (+ Q
    when ``noise``).  Scratch: F, tmp (n, n), xs (n,)."""
    jacobian_into(x, dt, ct, F)
    transition_into(x, dt, ct, xs)
    for i in range(x.shape[0]):
        x[i] = xs[i]
    _fpft(F, P, tmp)
    if noise:
        add_process_noise(P, dt, psd, turn_psd)


@njit(cache=True)
def update(x, P, z, R, y, S, SI, K, A, AP):
    """One EKF update with the position fix z (3,) in place, H = [I3 0] (Joseph form).

    Writes the innovation y (3,), its covariance S and S⁻¹ (3, 3), the gain K (n, 3); A and
    AP are (n, n) scratch.  Returns the NIS yᵀ S⁻¹ y.
    """
    n = x.shape[0]
    for i in range(3):
        for j in range(3):
            S[i, j] = P[i, j] + R[i, j]
        y[i] = z[i] - x[i]
    # S⁻¹ by cofactors (S is a 3 × 3 covariance).
    c00 = S[1, 1] * S[2, 2] - S[1, 2] * S[2, 1]
    c01 = S[1, 2] * S[2, 0] - S[1, 0] * S[2, 2]
    c02 = S[1, 0] * S[2, 1] - S[1, 1] * S[2, 0]
    det = S[0, 0] * c00 + S[0, 1] * c01 + S[0, 2] * c02
    SI[0, 0] = c00 / det
    SI[1, 0] = c01 / det
    SI[2, 0] = c02 / det
    SI[0, 1] = (S[0, 2] * S[2, 1] - S[0, 1] * S[2, 2]) / det
    SI[1, 1] = (S[0, 0] * S[2, 2] - S[0, 2] * S[2, 0]) / det
    SI[2, 1] = (S[0, 1] * S[2, 0] - S[0, 0] * S[2, 1]) / det
    SI[0, 2] = (S[0, 1] * S[1, 2] - S[0, 2] * S[1, 1]) / det
    SI[1, 2] = (S[0, 2] * S[1, 0] - S[0, 0] * S[1, 2]) / det
    SI[2, 2] = (S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]) / det
    # K = P Hᵀ S⁻¹: P Hᵀ is P's first three columns.
    for i in range(n):
        for j in range(3):
            K[i, j] = P[i, 0] * SI[0, j] + P[i, 1] * SI[1, j] + P[i, 2] * SI[2, j]
    for i in range(n):
        x[i] += K[i, 0] * y[0] + K[i, 1] * y[1] + K[i, 2] * y[2]
    # A = I − K H: K fills the first three columns.
    for i in range(n):
        for j in range(n):
            A[i, j] = (1.0 if i == j else 0.0) - (K[i, j] if j < 3 else 0.0)
    _apat_krk(A, P, K, R, AP)
    nis = 0.0
    for i in range(3):
        for j in range(3):
            nis += y[i] * SI[i, j] * y[j]
    return nis


@njit(cache=True)
def _apat_krk(A, P, K, R, AP):
    """P = A P Aᵀ + K R Kᵀ in place (AP (n, n) scratch)."""
    n = P.shape[0]
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += A[i, k] * P[k, j]
            AP[i, j] = acc
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += AP[i, k] * A[j, k]
            kr = 0.0
            for a in range(3):
                kra = K[i, 0] * R[0, a] + K[i, 1] * R[1, a] + K[i, 2] * R[2, a]
                kr += kra * K[j, a]
            P[i, j] = acc + kr


@njit(cache=True)
def predict_rows(x, dt0, step, first, ct, xs, pos, vel):
    """(pos[r], vel[r]) = f(x)[:3], f(x)[3:6] over dt0 + (first + r)·step, r = 0..len(pos) − 1
    (the mean only: both models are exact for constant parameters)."""
    for r in range(pos.shape[0]):
        transition_into(x, dt0 + step * (first + r), ct, xs)
        for i in range(3):
            pos[r, i] = xs[i]
            vel[r, i] = xs[i + 3]
