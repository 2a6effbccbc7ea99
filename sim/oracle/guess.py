"""Start guesses of the oracle's NLP: the flown path, and the ideal loiter circle pushed out of
the obstacles (the start decides where IPOPT ends up)."""

from __future__ import annotations

import math

import numpy as np

from flowtrack.sim.oracle.nlp import Problem
from flowtrack.sim.run.results import VehicleHistory
from flowtrack.sim.world.clearance import signed_distance
from flowtrack.sim.world.truth import ObstacleTruth

PUSH_EXTRA_M = 10.0  # the pushed-out circle keeps this much more than the NLP's clearance
PUSH_ITERS = 30
LOOKAHEAD_S = 1.5  # the pursuit of the reference aims this far ahead along it
CLIMB_TIME_S = 5.0  # ... and closes a height error over about this long


def controls_from_states(pb: Problem, states: np.ndarray) -> np.ndarray:
    """Per-interval (heading rate, flight-path angle) that move node k towards node k+1, clipped."""
    r = np.diff(states[:, 3]) / pb.dt_s
    sin_g = (np.diff(states[:, 2]) / pb.dt_s - pb.wind_mps[2]) / pb.speed_mps
    g = np.arcsin(np.clip(sin_g, -1.0, 1.0))
    return np.column_stack(
        [np.clip(r, -pb.max_turn_rate_rad_s, pb.max_turn_rate_rad_s), np.clip(g, -pb.max_dive_rad, pb.max_climb_rad)]
    )


def flown_guess(pb: Problem, flown: VehicleHistory, ticks_per_interval: int) -> tuple[np.ndarray, np.ndarray]:
    """The flown path at the nodes: positions and air heading (attitude yaw, unwrapped)."""
    idx = np.minimum(np.arange(pb.n_intervals + 1) * ticks_per_interval, len(flown.time_s) - 1)
    psi = np.unwrap(flown.attitude_rad[:, 2])[idx]
    states = np.column_stack([flown.uav_position_m[idx], psi])
    states[0] = pb.start_state
    return states, controls_from_states(pb, states)


def _push_out(pb: Problem, pos: np.ndarray, obstacles: list[ObstacleTruth], node_t: np.ndarray) -> np.ndarray:
    """Move each node horizontally away from every obstacle axis it is too close to."""
    need = pb.clearance_m + PUSH_EXTRA_M
    pos = pos.copy()
    for ob, nodes in zip(obstacles, pb.obstacles):
        g0 = np.asarray(ob.spec.geometry.anchor_m, float)
        for _ in range(PUSH_ITERS):
            idx = np.flatnonzero(nodes.active)
            if idx.size == 0:
                break
            # Shape-relative: move the points into the obstacle's frame at t = 0.
            rel = pos[idx] - (nodes.anchors_m[idx] - g0)
            short = need - signed_distance(ob.spec.geometry, rel)
            bad = short > 0.0
            if not bad.any():
                break
            k = idx[bad]
            away = pos[k, :2] - nodes.anchors_m[k, :2]
            norm = np.linalg.norm(away, axis=1, keepdims=True)
            away = np.where(norm > 1e-6, away / np.maximum(norm, 1e-6), np.array([[1.0, 0.0]]))
            pos[k, :2] += away * (short[bad][:, None] + 0.5)
    return pos


def circle_guess(
    pb: Problem,
    flown_states: np.ndarray,
    node_t: np.ndarray,
    switch_s: float,
    counter_clockwise: bool,
    obstacles: list[ObstacleTruth],
    flyable: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """The flown path until ``switch_s``, then the ideal loiter circle about the true target.

    On the circle the angular rate is the one at which the ground speed is V0 plus the wind
    (target velocity + tangential speed − wind has norm V0), the height is h* above the target,
    and the phase continues from where the flown path is at ``switch_s``.  The whole path is
    then pushed out of every obstacle (horizontally, away from its anchor).  With ``flyable``
    the guess is the pursuit of that path (:func:`pursue`), else the path itself with the
    headings of its chords.
    """
    k0 = int(min(max(round(switch_s / pb.dt_s), 1), pb.n_intervals))
    sign = 1.0 if counter_clockwise else -1.0
    tgt = pb.target_m
    tvel = np.gradient(tgt, node_t, axis=0) if len(node_t) > 1 else np.zeros_like(tgt)
    rel = flown_states[k0, :2] - tgt[k0, :2]
    theta = math.atan2(rel[1], rel[0])
    pos = flown_states[:, :3].copy()
    r_d = pb.standoff_radius_m
    w = np.asarray(pb.wind_mps[:2])
    for k in range(k0, pb.n_intervals + 1):
        pos[k, :2] = tgt[k, :2] + r_d * np.array([math.cos(theta), math.sin(theta)])
        pos[k, 2] = np.clip(tgt[k, 2] + pb.standoff_height_m, pb.min_altitude_m, pb.max_altitude_m)
        tangent = sign * np.array([-math.sin(theta), math.cos(theta)])
        u = tvel[k, :2] - w
        ut = float(u @ tangent)
        disc = ut * ut - float(u @ u) + pb.speed_mps**2
        s = -ut + math.sqrt(max(disc, 0.0))
        theta += sign * s / r_d * pb.dt_s
    ref = _push_out(pb, pos, obstacles, node_t)
    if flyable:
        return pursue(pb, ref, flown_states, k0)
    air = np.diff(ref[k0 - 1 :, :2], axis=0) / pb.dt_s - np.asarray(pb.wind_mps[:2])
    psi = flown_states[:, 3].copy()
    psi[k0:] = np.unwrap(np.concatenate([[psi[k0 - 1]], np.arctan2(air[:, 1], air[:, 0])]))[1:]
    states = np.column_stack([ref, psi])
    states[0] = pb.start_state
    return states, controls_from_states(pb, states)


def pursue(pb: Problem, ref_m: np.ndarray, states_before: np.ndarray, k0: int) -> tuple[np.ndarray, np.ndarray]:
    """A flyable path: ``states_before`` up to node ``k0``, then pure pursuit of ``ref_m``.

    The pursuit aims at the reference LOOKAHEAD_S ahead, turns and climbs within the limits and
    moves with the NLP's own step, so the guess has no dynamics defect after ``k0``.
    """
    n = pb.n_intervals
    states = np.array(states_before[: n + 1], float)
    controls = controls_from_states(pb, states)
    ahead = max(1, int(round(LOOKAHEAD_S / pb.dt_s)))
    wx, wy, wz = pb.wind_mps
    for k in range(k0, n):
        x, y, z, psi = states[k]
        aim = ref_m[min(k + ahead, n)]
        # Air heading that makes the ground track point at the aim point (crab for the wind).
        bearing = math.atan2(aim[1] - y, aim[0] - x)
        w_perp = -wx * math.sin(bearing) + wy * math.cos(bearing)
        want = bearing - math.asin(max(-1.0, min(1.0, w_perp / pb.speed_mps)))
        err = (want - psi + math.pi) % (2.0 * math.pi) - math.pi
        r = max(-pb.max_turn_rate_rad_s, min(pb.max_turn_rate_rad_s, err / (2.0 * pb.dt_s)))
        g = math.atan2(aim[2] - z, pb.speed_mps * CLIMB_TIME_S)
        g = max(-pb.max_dive_rad, min(pb.max_climb_rad, g))
        z_next = min(max(z + (pb.speed_mps * math.sin(g) + wz) * pb.dt_s, pb.min_altitude_m), pb.max_altitude_m)
        g = math.asin(max(-1.0, min(1.0, ((z_next - z) / pb.dt_s - wz) / pb.speed_mps)))
        states[k + 1] = arc_step(pb, states[k], (r, g), pb.dt_s)
        controls[k] = (r, g)
    return states, controls


def arc_step(pb: Problem, state, control, dt_s: float) -> np.ndarray:
    """The NLP's step (sim/oracle/nlp.py) in NumPy: constant heading rate and climb for dt_s."""
    x, y, z, psi = state
    r, g = control
    half = 0.5 * r * dt_s
    vh = pb.speed_mps * math.cos(g) * dt_s * (1.0 - half**2 / 6.0 + half**4 / 120.0)
    wx, wy, wz = pb.wind_mps
    return np.array(
        [
            x + vh * math.cos(psi + half) + wx * dt_s,
            y + vh * math.sin(psi + half) + wy * dt_s,
            z + (pb.speed_mps * math.sin(g) + wz) * dt_s,
            psi + r * dt_s,
        ]
    )
