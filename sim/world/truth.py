"""World truth: where the target and the obstacles are at any time (exact, closed form).

The planner never sees these objects; it sees fixes from :mod:`flowtrack.sim.world.sensor`.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flowtrack.planner.types import Vec3
from flowtrack.sim.scenario.spec import ObstacleSpec, ScenarioError, TargetMotion, TargetSpec

_STOP_SPEED_MPS = 1e-9


class PolylinePath:
    """Constant-speed motion along straight segments through waypoints (optionally looping).

    Without ``loop`` the mover stops at the last waypoint; with ``loop`` it returns to the start
    and repeats forever.
    """

    def __init__(self, start_m: Vec3, waypoints_m: tuple[Vec3, ...], speed_mps: float, loop: bool):
        points = [np.asarray(start_m, float)] + [np.asarray(w, float) for w in waypoints_m]
        if loop:
            points.append(points[0])
        self.points = np.array(points)
        seg = np.diff(self.points, axis=0)
        self.seg_len = np.linalg.norm(seg, axis=1)
        self.seg_dir = np.divide(seg, self.seg_len[:, None], out=np.zeros_like(seg), where=self.seg_len[:, None] > 0)
        self.cum = np.concatenate([[0.0], np.cumsum(self.seg_len)])
        self.total_m = float(self.cum[-1])
        self.speed = speed_mps
        self.loop = loop

    def state(self, time_s: float) -> tuple[np.ndarray, np.ndarray]:
        s = self.speed * time_s
        if self.total_m <= 0.0:
            return self.points[0].copy(), np.zeros(3)
        if self.loop:
            s = s % self.total_m
        elif s >= self.total_m:
            return self.points[-1].copy(), np.zeros(3)
        i = min(int(np.searchsorted(self.cum, s, side="right")) - 1, len(self.seg_len) - 1)
        along = s - self.cum[i]
        return self.points[i] + self.seg_dir[i] * along, self.seg_dir[i] * self.speed

    def states(self, times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`state` at many times at once: positions and velocities (N, 3), the same
        arithmetic element by element."""
        times_s = np.asarray(times_s, float)
        n = times_s.shape[0]
        if self.total_m <= 0.0:
            return np.tile(self.points[0], (n, 1)), np.zeros((n, 3))
        s = self.speed * times_s
        stopped = np.zeros(n, bool)
        if self.loop:
            s = s % self.total_m
        else:
            stopped = s >= self.total_m
        i = np.minimum(np.searchsorted(self.cum, s, side="right") - 1, len(self.seg_len) - 1)
        along = s - self.cum[i]
        pos = self.points[i] + self.seg_dir[i] * along[:, None]
        vel = self.seg_dir[i] * self.speed
        pos[stopped] = self.points[-1]
        vel[stopped] = 0.0
        return pos, vel


@dataclass(frozen=True, slots=True)
class _LegStart:
    time_s: float
    position_m: np.ndarray
    velocity_mps: np.ndarray
    duration_s: float  # math.inf for the open-ended tail after the last leg
    turn_rate_rad_s: float
    accel_mps2: float


def _leg_motion(
    p0: np.ndarray, v0: np.ndarray, omega: float, accel: float, tau: float
) -> tuple[np.ndarray, np.ndarray]:
    """Position and velocity after ``tau`` s of a turn at ``omega`` (about +z) with ``accel``
    along the velocity, starting from (p0, v0).  Exact: the speed is s0 + a·t (held at zero
    once it reaches zero), the horizontal direction rotates at omega, the climb angle is kept.
    """
    s0 = float(np.linalg.norm(v0))
    if s0 < _STOP_SPEED_MPS:
        return p0.copy(), np.zeros(3)
    if accel < 0.0:
        tau_stop = s0 / -accel
        if tau > tau_stop:
            p, _ = _leg_motion(p0, v0, omega, accel, tau_stop)
            return p, np.zeros(3)
    horizontal = math.hypot(v0[0], v0[1])
    ch, sz = horizontal / s0, v0[2] / s0
    phi0 = math.atan2(v0[1], v0[0]) if horizontal > 0 else 0.0
    distance = s0 * tau + 0.5 * accel * tau * tau
    if abs(omega) < 1e-12:
        hx, hy = math.cos(phi0) * distance, math.sin(phi0) * distance
    else:
        # ∫0^τ (s0 + a t) e^{i(φ0 + ω t)} dt, in closed form.
        e0 = complex(math.cos(phi0), math.sin(phi0))
        et = complex(math.cos(omega * tau), math.sin(omega * tau))
        iw = complex(0.0, omega)
        integral = s0 * (et - 1.0) / iw + accel * (tau * et / iw - (et - 1.0) / (iw * iw))
        h = e0 * integral
        hx, hy = h.real, h.imag
    speed = s0 + accel * tau
    phi = phi0 + omega * tau
    position = p0 + np.array([ch * hx, ch * hy, sz * distance])
    velocity = speed * np.array([ch * math.cos(phi), ch * math.sin(phi), sz])
    return position, velocity


def _leg_motion_many(
    p0: np.ndarray, v0: np.ndarray, omega: float, accel: float, tau: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_leg_motion` at many ``tau`` (n,) at once ((n, 3) each; the same formulas)."""
    n = tau.shape[0]
    s0 = float(np.linalg.norm(v0))
    if s0 < _STOP_SPEED_MPS:
        return np.tile(p0, (n, 1)), np.zeros((n, 3))
    stopped = np.zeros(n, bool)
    if accel < 0.0:
        tau_stop = s0 / -accel
        stopped = tau > tau_stop
        tau = np.where(stopped, tau_stop, tau)
    horizontal = math.hypot(v0[0], v0[1])
    ch, sz = horizontal / s0, v0[2] / s0
    phi0 = math.atan2(v0[1], v0[0]) if horizontal > 0 else 0.0
    distance = s0 * tau + 0.5 * accel * tau * tau
    if abs(omega) < 1e-12:
        hx, hy = math.cos(phi0) * distance, math.sin(phi0) * distance
    else:
        e0 = complex(math.cos(phi0), math.sin(phi0))
        et = np.cos(omega * tau) + 1j * np.sin(omega * tau)
        iw = complex(0.0, omega)
        integral = s0 * (et - 1.0) / iw + accel * (tau * et / iw - (et - 1.0) / (iw * iw))
        h = e0 * integral
        hx, hy = h.real, h.imag
    speed = s0 + accel * tau
    phi = phi0 + omega * tau
    position = p0[None, :] + np.column_stack([ch * hx, ch * hy, sz * distance])
    velocity = speed[:, None] * np.column_stack([ch * np.cos(phi), ch * np.sin(phi), np.full(n, sz)])
    velocity[stopped] = 0.0
    return position, velocity


class TargetTruth:
    """The true target trajectory of a scenario, exact at any time."""

    def __init__(self, spec: TargetSpec, file: Path | None = None):
        self.spec = spec
        self._path: PolylinePath | None = None
        self._legs: list[_LegStart] = []
        if spec.motion is TargetMotion.WAYPOINTS:
            self._path = PolylinePath(spec.position_m, spec.waypoints_m, spec.speed_mps, spec.loop)
            return
        t = 0.0
        p = np.asarray(spec.position_m, float)
        v = np.asarray(spec.velocity_mps, float)
        for i, leg in enumerate(spec.legs):
            if leg.velocity_mps is not None:
                v = np.asarray(leg.velocity_mps, float)
            if leg.accel_mps2 > 0.0 and np.linalg.norm(v) < _STOP_SPEED_MPS:
                raise ScenarioError(
                    f"{file}: target.legs[{i}].accel_mps2: the target is stopped at the "
                    f"start of this leg, so acceleration along its velocity has no direction; "
                    f"set target.legs[{i}].velocity_mps"
                )
            self._legs.append(_LegStart(t, p, v, leg.duration_s, leg.turn_rate_rad_s, leg.accel_mps2))
            p, v = _leg_motion(p, v, leg.turn_rate_rad_s, leg.accel_mps2, leg.duration_s)
            t += leg.duration_s
        self._legs.append(_LegStart(t, p, v, math.inf, 0.0, 0.0))
        self._starts = [leg.time_s for leg in self._legs]

    def states(self, times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """True positions and velocities (N, 3) at many times: closed form for all at once
        along waypoints; leg by leg otherwise."""
        if self._path is not None:
            return self._path.states(times_s)
        t = np.asarray(times_s, float).reshape(-1)
        pos = np.empty((t.shape[0], 3))
        vel = np.empty((t.shape[0], 3))
        leg_of = np.maximum(np.searchsorted(self._starts, t, side="right") - 1, 0)
        for i in np.unique(leg_of):
            leg = self._legs[i]
            rows = leg_of == i
            pos[rows], vel[rows] = _leg_motion_many(
                leg.position_m,
                leg.velocity_mps,
                leg.turn_rate_rad_s,
                leg.accel_mps2,
                np.maximum(t[rows] - leg.time_s, 0.0),
            )
        return pos, vel

    def state(self, time_s: float) -> tuple[np.ndarray, np.ndarray]:
        """True (position_m, velocity_mps) at ``time_s`` (ENU)."""
        if self._path is not None:
            return self._path.state(time_s)
        i = max(bisect.bisect_right(self._starts, time_s) - 1, 0)
        leg = self._legs[i]
        return _leg_motion(
            leg.position_m, leg.velocity_mps, leg.turn_rate_rad_s, leg.accel_mps2, max(time_s - leg.time_s, 0.0)
        )


class ObstacleTruth:
    """Where one obstacle's anchor is, and whether it exists, at any time."""

    def __init__(self, spec: ObstacleSpec):
        self.spec = spec
        self._anchor0 = np.asarray(spec.geometry.anchor_m, float)
        self._path = (
            PolylinePath(spec.geometry.anchor_m, spec.waypoints_m, spec.speed_mps, spec.loop)
            if spec.waypoints_m
            else None
        )
        self._velocity = None if spec.velocity_mps is None else np.asarray(spec.velocity_mps, float)

    @property
    def fixed(self) -> bool:
        """Whether the anchor never moves (no waypoints, no velocity)."""
        return self._path is None and self._velocity is None

    def anchor(self, time_s: float) -> np.ndarray:
        if self._path is not None:
            return self._path.state(time_s)[0]
        if self._velocity is not None:
            return self._anchor0 + self._velocity * time_s
        return self._anchor0

    def anchors(self, times_s: np.ndarray) -> np.ndarray:
        """Anchors (N, 3) at many times (for an obstacle that never moves, a read-only view of
        one row: a town of buildings keeps no copy per tick)."""
        if self._path is None:
            if self._velocity is None:
                # anchor + t·0 as the moving form computes it, t >= 0 (so -0.0 becomes 0.0).
                return np.broadcast_to(self._anchor0 + 0.0, (np.shape(times_s)[0], 3))
            v = self._velocity
            return self._anchor0[None, :] + times_s[:, None] * v[None, :]
        return np.array([self._path.state(t)[0] for t in times_s])

    def present(self, time_s: float) -> bool:
        return self.spec.known().known_at(time_s)

    def presence(self, times_s: np.ndarray) -> np.ndarray:
        mask = np.ones(times_s.shape, bool)
        if self.spec.appear_s is not None:
            mask &= times_s >= self.spec.appear_s
        if self.spec.disappear_s is not None:
            mask &= times_s < self.spec.disappear_s
        return mask
