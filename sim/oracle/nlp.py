"""The oracle's optimal-control problem: direct multiple shooting with CasADi + IPOPT.

States per node (x, y, z, ψ): ENU position and air heading (unwrapped); controls per interval
(r, γ): heading rate and flight-path angle, both held over the interval.  One interval of
``dt`` is integrated in closed form (constant r and γ give an arc):

    Δx = V0 cos γ · dt · cos(ψ + r dt/2) · sinc(r dt/2) + w_x dt       (same for y with sin)
    Δz = (V0 sin γ + w_z) dt,   Δψ = r dt

the point-mass vehicle's kinematics (sim/vehicles/pointmass.py: constant airspeed, ground
velocity = air velocity + steady wind) exactly, so the 120 Hz replay of the same controls
(sim/oracle/replay.py) lands on the nodes.  sinc is its Taylor series to u⁴ (|u| < 0.1 here,
error below 1e-10).

Clearance uses smooth LOWER bounds of the exact signed distance of sim/world/clearance.py (so a
path that satisfies them is clear of the true shape; proofs in the comments of each shape):
the constraint ``lower_bound ≥ safety_margin + buffer`` at every node where the obstacle
exists in the interval around the node.  The buffer covers the path between nodes.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from flowtrack.planner.types import ObstacleGeometry, Shape

SMOOTH_M = 0.5  # δ of the smooth |q| and ε of the smooth max/relu, m
SQRT_FLOOR_M2 = 1e-6  # keeps sqrt differentiable at 0; overestimates by ≤ 1e-3 m
REGULARISER_M2 = 0.01  # weight of the mean squared normalised turn and climb commands
# IPOPT works on scaled variables (positions in 100 m, heading in rad; defects likewise).
STATE_SCALE = np.array([100.0, 100.0, 100.0, 1.0])


@dataclass(frozen=True, slots=True)
class ObstacleNodes:
    """One obstacle as the NLP sees it: true geometry, anchor and presence at every node."""

    name: str
    geometry: ObstacleGeometry
    anchors_m: np.ndarray  # (N+1, 3)
    active: np.ndarray  # (N+1,) bool: present somewhere in [t_{k-1}, t_{k+1}]


@dataclass(frozen=True, slots=True)
class Problem:
    """Everything the NLP needs (SI, ENU)."""

    dt_s: float
    n_intervals: int
    speed_mps: float
    wind_mps: tuple[float, float, float]
    max_turn_rate_rad_s: float
    max_climb_rad: float
    max_dive_rad: float
    min_altitude_m: float
    max_altitude_m: float
    start_state: np.ndarray  # (4,) x, y, z, ψ
    target_m: np.ndarray  # (N+1, 3) true target at the nodes
    weight: np.ndarray  # (N+1,) 1 where the metrics score (t ≥ settle_s), else 0
    standoff_radius_m: float
    standoff_height_m: float
    clearance_m: float  # safety margin + buffer the nodes must keep
    obstacles: tuple[ObstacleNodes, ...]


@dataclass(frozen=True, slots=True)
class Solution:
    states: np.ndarray  # (N+1, 4)
    controls: np.ndarray  # (N, 2) r, γ
    objective: float
    status: str
    iterations: int
    solve_s: float


def _abs_lower(q):
    """Smooth lower bound of |q|: sqrt(q² + δ²) − δ ∈ [|q| − δ, |q|]."""
    return ca.sqrt(q * q + SMOOTH_M**2) - SMOOTH_M


def _relu_lower(a):
    """Smooth max(a, 0) from below for a ≥ 0; in (−ε/2, 0) for a < 0."""
    return 0.5 * (a + ca.sqrt(a * a + SMOOTH_M**2) - SMOOTH_M)


def _max_lower(a, b):
    """Smooth lower bound of max(a, b) (≤ max(a, b) everywhere)."""
    return 0.5 * (a + b + ca.sqrt((a - b) ** 2 + SMOOTH_M**2) - SMOOTH_M)


def _orthogonal_outside(faces):
    """‖relu(faces)‖ from below: the exact outside distance of a box whose face offsets from
    the point are ``faces`` (box, cylinder in its meridian plane).  Each relu term lies below
    its exact value or below ε/2 in size, so f² ≤ sd² + k ε²/4: RELU_SLACK_M covers that."""
    s = SQRT_FLOOR_M2
    for a in faces:
        s = s + _relu_lower(a) ** 2
    # Inside, the deepest face (a smooth min(max face, 0), never positive) keeps a gradient
    # that points out, so a start inside the shape can leave it; outside it is ≈ 0 and ≤ 0.
    deepest = faces[0]
    for a in faces[1:]:
        deepest = _max_lower(deepest, a)
    return ca.sqrt(s) + 0.5 * (deepest - ca.sqrt(deepest * deepest + SMOOTH_M**2))


# f ≥ c guarantees sd ≥ sqrt(c² − 3ε²/4) ≥ c − RELU_SLACK_M for c ≥ 5 m.
RELU_SLACK_M = 0.02


def clearance_lower_bound(geometry: ObstacleGeometry, p, anchor):
    """A smooth CasADi expression ≤ the exact signed distance from ``p`` to the shape at ``anchor``."""
    d = p - anchor
    if geometry.shape is Shape.SPHERE:
        return ca.sqrt(ca.sumsqr(d) + SMOOTH_M**2) - SMOOTH_M - geometry.radius_m
    c, s = math.cos(geometry.yaw_rad), math.sin(geometry.yaw_rad)
    bx, by, bz = c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]
    if geometry.shape is Shape.BOX:
        lx, ly, lz = geometry.size_m
        return _orthogonal_outside([_abs_lower(bx) - lx / 2, _abs_lower(by) - ly / 2, _abs_lower(bz - lz / 2) - lz / 2])
    if geometry.shape is Shape.CYLINDER:
        rho = ca.sqrt(bx * bx + by * by + SMOOTH_M**2) - SMOOTH_M
        h = geometry.height_m
        return _orthogonal_outside([rho - geometry.radius_m, _abs_lower(bz - h / 2) - h / 2])
    if geometry.shape is Shape.CONE:
        # The cone is the convex set {z ≥ 0} ∩ {ρh + zR ≤ Rh}: its distance is at least the
        # distance to either half-space, so a smooth lower max of the two is a lower bound.
        R, h = geometry.radius_m, geometry.height_m
        rho = ca.sqrt(bx * bx + by * by + SMOOTH_M**2) - SMOOTH_M
        slant = (rho * h + bz * R - R * h) / math.hypot(R, h)
        return _max_lower(-bz, slant)
    axes = np.asarray(geometry.semi_axes_m, float)
    expo = (1.0, 1.0, 1.0) if geometry.shape is Shape.ELLIPSOID else tuple(geometry.exponents)
    if len(set(expo)) == 1 and expo[0] >= 1.0:
        # Gauge bound: S is convex and symmetric with the ball of radius min(a) inside it
        # (the ellipsoid Σ(x/a)² ≤ 1 lies inside Σ|x/a|^(2e) ≤ 1 for e ≥ 1), so S ⊕ B((k−1)·a_min)
        # ⊆ kS and a point on the boundary of kS is at least (k − 1)·a_min from S.
        e = expo[0]
        gamma = sum(((q / a) ** 2) ** e for q, a in zip((bx, by, bz), axes))
        return (gamma + 1e-12) ** (1.0 / (2.0 * e)) * axes.min() - axes.min()
    # Any other superellipsoid lies inside its bounding box: the box's distance is a lower bound.
    return _orthogonal_outside([_abs_lower(q) - a for q, a in zip((bx, by, bz), axes)])


def _step(pb: Problem, x, u):
    psi, r, g = x[3], u[0], u[1]
    dt = pb.dt_s
    half = 0.5 * r * dt
    sinc = 1.0 - half**2 / 6.0 + half**4 / 120.0
    vh = pb.speed_mps * ca.cos(g) * dt * sinc
    wx, wy, wz = pb.wind_mps
    return ca.vertcat(
        x[0] + vh * ca.cos(psi + half) + wx * dt,
        x[1] + vh * ca.sin(psi + half) + wy * dt,
        x[2] + (pb.speed_mps * ca.sin(g) + wz) * dt,
        psi + r * dt,
    )


def solve(
    pb: Problem,
    guess_states: np.ndarray,
    guess_controls: np.ndarray,
    *,
    max_wall_s: float = 50.0,
    max_iter: int = 3000,
    print_level: int = 0,
    ipopt_options: dict | None = None,
) -> Solution:
    """Solve the NLP from a guess ((N+1, 4) states, (N, 2) controls) with IPOPT.

    ``max_wall_s`` bounds IPOPT's wall time (the last iterate is returned; the replay decides
    whether it is a feasible path); ``ipopt_options`` override the IPOPT options set here.
    """
    started = time.perf_counter()
    n = pb.n_intervals
    Xs = ca.MX.sym("X", 4, n + 1)
    X = ca.diag(STATE_SCALE) @ Xs
    U = ca.MX.sym("U", 2, n)
    xs, us, xn = ca.SX.sym("x", 4), ca.SX.sym("u", 2), ca.SX.sym("xn", 4)
    defect = ca.Function("defect", [xs, us, xn], [(_step(pb, xs, us) - xn) / STATE_SCALE])
    tgt, w = ca.SX.sym("tgt", 3), ca.SX.sym("w")
    horiz = ca.sqrt((xs[0] - tgt[0]) ** 2 + (xs[1] - tgt[1]) ** 2 + 1e-4)
    track = ca.Function(
        "track",
        [xs, tgt, w],
        [w * ((horiz - pb.standoff_radius_m) ** 2 + (xs[2] - tgt[2] - pb.standoff_height_m) ** 2)],
    )
    reg = ca.Function(
        "reg", [us], [(us[0] / pb.max_turn_rate_rad_s) ** 2 + (us[1] / max(pb.max_climb_rad, pb.max_dive_rad)) ** 2]
    )
    n_scored = max(float(pb.weight.sum()), 1.0)
    J = ca.sum2(track.map(n + 1)(X, pb.target_m.T, pb.weight[None, :])) / n_scored
    J = J + REGULARISER_M2 * ca.sum2(reg.map(n)(U)) / n
    g = [ca.vec(defect.map(n)(X[:, :-1], U, X[:, 1:]))]
    lbg, ubg = [np.zeros(4 * n)], [np.zeros(4 * n)]
    anc = ca.SX.sym("anchor", 3)
    for ob in pb.obstacles:
        idx = np.flatnonzero(ob.active)
        if idx.size == 0:
            continue
        f = ca.Function("clear", [xs, anc], [clearance_lower_bound(ob.geometry, xs[:3], anc)])
        g.append(ca.vec(f.map(idx.size)(X[:, idx.tolist()], ob.anchors_m[idx].T)))
        lbg.append(np.full(idx.size, pb.clearance_m + RELU_SLACK_M))
        ubg.append(np.full(idx.size, np.inf))
    z = ca.vertcat(ca.vec(Xs), ca.vec(U))
    big = 1e7
    lbx_x = np.tile([-big, -big, pb.min_altitude_m, -big], (n + 1, 1))
    ubx_x = np.tile([big, big, pb.max_altitude_m, big], (n + 1, 1))
    lbx_x[0], ubx_x[0] = pb.start_state, pb.start_state
    lbx_u = np.tile([-pb.max_turn_rate_rad_s, -pb.max_dive_rad], (n, 1))
    ubx_u = np.tile([pb.max_turn_rate_rad_s, pb.max_climb_rad], (n, 1))
    lbx = np.concatenate([(lbx_x / STATE_SCALE).ravel(), lbx_u.ravel()])
    ubx = np.concatenate([(ubx_x / STATE_SCALE).ravel(), ubx_u.ravel()])
    x0 = np.concatenate(
        [(np.asarray(guess_states, float) / STATE_SCALE).ravel(), np.asarray(guess_controls, float).ravel()]
    )
    x0 = np.clip(x0, lbx, ubx)
    opts: dict[str, Any] = {
        "print_time": False,
        "ipopt": {
            "print_level": print_level,
            "max_iter": max_iter,
            "max_wall_time": max_wall_s,
            "tol": 1e-6,
            "constr_viol_tol": 1e-7,
            "acceptable_tol": 1e-4,
            "acceptable_constr_viol_tol": 1e-6,
            # Monotone barrier from a small μ: the start is a good path, and the adaptive rule
            # took 3-6 times the iterations (circle-cutter: 1742 vs 278 from the same start).
            "mu_strategy": "monotone",
            "mu_init": 1e-3,
            "sb": "yes",
            **(ipopt_options or {}),
        },
    }
    problem = {"x": z, "f": J, "g": ca.vertcat(*g)}
    solver = ca.nlpsol("oracle", "ipopt", problem, opts)
    res = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=np.concatenate(lbg), ubg=np.concatenate(ubg))
    stats = solver.stats()
    sol = np.asarray(res["x"]).ravel()
    states = sol[: 4 * (n + 1)].reshape(n + 1, 4) * STATE_SCALE
    controls = np.clip(sol[4 * (n + 1) :].reshape(n, 2), lbx_u, ubx_u)
    return Solution(
        states,
        controls,
        float(res["f"]),
        str(stats.get("return_status", "?")),
        int(stats.get("iter_count", -1)),
        time.perf_counter() - started,
    )
