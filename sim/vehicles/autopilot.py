"""Successive-loop-closure autopilot (Beard & McLain, *Small Unmanned Aircraft*, ch. 6).

Pure SI/ENU: it never sees JSBSim.  The adapter (:mod:`flowtrack.sim.vehicles.jsbsim_fdm`) feeds it measured
signals and writes its outputs to the aircraft.  Loops, named ``<output>_from_<input>`` as in
mavsim (each one a :class:`Pid` block)::

    course χ_c ──roll_from_course (PI + feed-forward atan(V·χ̇_c/g))──> bank φ_c
    bank φ_c ───aileron_from_roll (PID, rate damping on p)───────────> aileron δa
    climb γ_c ──pitch_from_flight_path (PI, bias = trim α)───────────> pitch θ_c
    pitch θ_c ──elevator_from_pitch (PID, damping on q − q_turn)─────> elevator δe
    speed V_c ──airspeed_from_throttle (PI, bias = trim throttle)────> throttle δt
    sideslip β ─rudder_from_sideslip (PI) + washed-out yaw damper r──> rudder δr

The outer loops (course, flight path, airspeed) run every ``outer_divisor``-th call of
:meth:`Autopilot.update_inner`; the caller decides by calling :meth:`Autopilot.update_outer`.

Symbols and sign conventions
----------------------------
========  ==========================================================  =========
symbol    meaning                                                     unit
========  ==========================================================  =========
χ, chi    course of the ground velocity, ENU (0 = east, CCW +)        rad
γ, gamma  flight-path (climb) angle of the ground velocity, up +      rad
φ, phi    bank, right wing down +                                     rad
θ, theta  pitch, nose up +                                            rad
p, q, r   body rates (roll right +, pitch up +, yaw nose right +)     rad/s
β, beta   sideslip, air from the right +                              rad
δe        elevator, normalised [-1, 1], + pitches nose DOWN           –
δa        aileron, normalised [-1, 1], + rolls right                  –
δr        rudder, normalised [-1, 1], + yaws nose LEFT                –
δt        throttle, [0, 1]                                            –
========  ==========================================================  =========

A left turn in ENU is χ̇ > 0 and needs φ < 0, so the feed-forward bank is
φ_ff = −atan(V_g·χ̇_c/g).  In a steady banked turn the body pitch rate is
q_turn = (g/V)·sin φ·tan φ; the pitch loop damps q − q_turn, not q, so it does not fight the turn.
The surface outputs are increments on the aircraft's own trim (JSBSim keeps the trim in
``fcs/pitch-trim-cmd-norm``); the throttle output is absolute.
"""

from __future__ import annotations

import math

from flowtrack.planner.types import GRAVITY_MPS2
from flowtrack.sim.vehicles.aircraft_data import AutopilotGains, PidGains

TWO_PI = 2.0 * math.pi
SPEED_PRIORITY_DEADBAND_MPS = 2.0  # airspeed deficit tolerated before climb is traded for speed
SPEED_PRIORITY_RAD_PER_MPS = 0.05  # climb angle given up per m/s of deficit beyond the deadband
ALPHA_LIMIT_GAIN = 4.0  # nose-down elevator per rad of angle of attack beyond the limit


class Pid:
    """u = bias + kp·e + ki·∫e dt − kd·rate, clipped to [lo, hi].

    Anti-windup by conditional integration: the integral only grows while the output is not
    saturated, or while the error drives it back out of saturation.
    """

    __slots__ = ("kp", "ki", "kd", "lo", "hi", "dt_s", "bias", "integral")

    def __init__(self, gains: PidGains, lo: float, hi: float, dt_s: float, bias: float = 0.0):
        self.kp, self.ki, self.kd = gains.kp, gains.ki, gains.kd
        self.lo, self.hi, self.dt_s = lo, hi, dt_s
        self.bias = bias
        self.integral = 0.0

    def update(self, error: float, rate: float = 0.0) -> float:
        u = self.bias + self.kp * error + self.ki * self.integral - self.kd * rate
        if u >= self.hi:
            if error < 0.0:
                self.integral += error * self.dt_s
            return self.hi
        if u <= self.lo:
            if error > 0.0:
                self.integral += error * self.dt_s
            return self.lo
        self.integral += error * self.dt_s
        return u


class Autopilot:
    """Cascaded PID autopilot; outputs are plain float attributes (no allocation per tick).

    Parameters
    ----------
    gains : the aircraft's gains (``aircraft/<name>/autopilot.toml``).
    inner_rate_hz : rate of :meth:`update_inner` (Hz); the outer loops run at
        ``inner_rate_hz / gains.outer_divisor``.
    max_bank_rad, max_pitch_rad : limits of the bank and pitch commands (rad, > 0).
    max_climb_rad, max_dive_rad : limits of the commanded flight-path angle (rad, > 0).
    trim_throttle, trim_alpha_rad : the trimmed throttle and angle of attack, biases of the
        airspeed and flight-path loops so that the first tick is already in trim.
    """

    def __init__(
        self,
        gains: AutopilotGains,
        inner_rate_hz: float,
        *,
        max_bank_rad: float,
        max_pitch_rad: float,
        max_climb_rad: float,
        max_dive_rad: float,
        trim_throttle: float,
        trim_alpha_rad: float,
        max_alpha_rad: float = math.inf,
    ):
        dt_inner = 1.0 / inner_rate_hz
        dt_outer = gains.outer_divisor * dt_inner
        self.outer_divisor = gains.outer_divisor
        self.max_bank_rad = max_bank_rad
        self.max_climb_rad = max_climb_rad
        self.max_dive_rad = max_dive_rad
        self.max_alpha_rad = max_alpha_rad
        self.roll_from_course = Pid(gains.roll_from_course, -max_bank_rad, max_bank_rad, dt_outer)
        # its bias is γ_c + trim α, so the output is the whole pitch command, clipped once
        self.trim_alpha_rad = trim_alpha_rad
        self.pitch_from_flight_path = Pid(
            gains.pitch_from_flight_path, -max_pitch_rad, max_pitch_rad, dt_outer, bias=trim_alpha_rad
        )
        self.airspeed_from_throttle = Pid(gains.airspeed_from_throttle, 0.0, 1.0, dt_outer, bias=trim_throttle)
        self.aileron_from_roll = Pid(gains.aileron_from_roll, -1.0, 1.0, dt_inner)
        # elevator_from_pitch works in "nose-up" sense; its output is negated into δe
        self.elevator_from_pitch = Pid(gains.elevator_from_pitch, -1.0, 1.0, dt_inner)
        self.rudder_from_sideslip = Pid(gains.rudder_from_sideslip, -1.0, 1.0, dt_inner)
        self.yaw_damper_gain = gains.yaw_damper_gain
        self.washout_alpha = dt_inner / max(gains.yaw_damper_tau_s, dt_inner)
        self.r_lowpass = 0.0
        # commands
        self.course_cmd_rad = 0.0
        self.climb_cmd_rad = 0.0
        self.course_rate_cmd_rad_s = 0.0
        self.airspeed_cmd_mps = 1.0
        # intermediate commands and outputs
        self.bank_cmd_rad = 0.0
        self.pitch_cmd_rad = trim_alpha_rad
        self.q_turn_rad_s = 0.0
        self.elevator_norm = 0.0
        self.aileron_norm = 0.0
        self.rudder_norm = 0.0
        self.throttle_norm = trim_throttle

    def set_command(self, course_rad: float, climb_rad: float, course_rate_rad_s: float, airspeed_mps: float) -> None:
        """New targets: course (ENU, rad), flight-path angle (rad, clipped to the limits),
        feed-forward course rate (rad/s, CCW +) and true airspeed (m/s)."""
        self.course_cmd_rad = course_rad
        self.climb_cmd_rad = min(max(climb_rad, -self.max_dive_rad), self.max_climb_rad)
        self.course_rate_cmd_rad_s = course_rate_rad_s
        self.airspeed_cmd_mps = airspeed_mps

    def update_outer(self, airspeed_mps: float, ground_speed_mps: float, course_rad: float, climb_rad: float) -> None:
        """Course → bank, flight path → pitch, airspeed → throttle (call at the outer rate)."""
        e_chi = (self.course_cmd_rad - course_rad + math.pi) % TWO_PI - math.pi
        phi_ff = -math.atan(ground_speed_mps * self.course_rate_cmd_rad_s / GRAVITY_MPS2)
        rfc = self.roll_from_course
        rfc.bias = phi_ff
        # course error > 0 means turn left, i.e. bank negative: feed the loop −e
        phi_c = rfc.update(-e_chi)
        self.bank_cmd_rad = phi_c
        # Speed before height: with airspeed well below the command (a climbing turn at full
        # throttle) give up climb angle, so the guidance can never fly the aircraft into a stall.
        deficit = self.airspeed_cmd_mps - SPEED_PRIORITY_DEADBAND_MPS - airspeed_mps
        climb_cmd = self.climb_cmd_rad
        if deficit > 0.0:
            climb_cmd = max(climb_cmd - SPEED_PRIORITY_RAD_PER_MPS * deficit, -self.max_dive_rad)
        pfp = self.pitch_from_flight_path
        pfp.bias = climb_cmd + self.trim_alpha_rad
        self.pitch_cmd_rad = pfp.update(climb_cmd - climb_rad)
        self.throttle_norm = self.airspeed_from_throttle.update(self.airspeed_cmd_mps - airspeed_mps)
        self.q_turn_rad_s = GRAVITY_MPS2 / max(airspeed_mps, 1.0) * math.sin(phi_c) * math.tan(phi_c)

    def update_inner(
        self,
        roll_rad: float,
        pitch_rad: float,
        p_rad_s: float,
        q_rad_s: float,
        r_rad_s: float,
        beta_rad: float,
        alpha_rad: float = 0.0,
    ) -> None:
        """Bank → aileron, pitch → elevator, sideslip and yaw rate → rudder (every tick)."""
        self.aileron_norm = self.aileron_from_roll.update(self.bank_cmd_rad - roll_rad, p_rad_s)
        elevator = -self.elevator_from_pitch.update(self.pitch_cmd_rad - pitch_rad, q_rad_s - self.q_turn_rad_s)
        if alpha_rad > self.max_alpha_rad:
            # Angle-of-attack limiter: push the nose down (δe > 0) whatever the pitch loop asks.
            elevator = min(1.0, elevator + ALPHA_LIMIT_GAIN * (alpha_rad - self.max_alpha_rad))
        self.elevator_norm = elevator
        self.r_lowpass += (r_rad_s - self.r_lowpass) * self.washout_alpha
        # β > 0 (air from the right) needs the nose to the right: rudder < 0
        rudder = self.yaw_damper_gain * (r_rad_s - self.r_lowpass) - self.rudder_from_sideslip.update(beta_rad)
        self.rudder_norm = -1.0 if rudder < -1.0 else (1.0 if rudder > 1.0 else rudder)
