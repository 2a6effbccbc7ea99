"""When a 6-DOF vehicle has left controlled flight: the divergence criteria of
:mod:`flowtrack.sim.vehicles.base` (NaN state, ground contact, airspeed far below the stall, an
angle of attack beyond the stall or an attitude past the departure limits held for a while)
applied to its SI state once per outer-loop tick."""

from __future__ import annotations

import math

from flowtrack.sim.run.results import Termination
from flowtrack.sim.vehicles import base
from flowtrack.sim.vehicles.base import VehicleDiverged


class DivergenceWatch:
    """Counts the persistent conditions between ticks and raises
    :class:`~flowtrack.sim.vehicles.base.VehicleDiverged` with a message naming ``model``, what
    happened and when.  ``stall_alpha_rad`` and ``stall_speed_mps`` are the aircraft's;
    ``rate_hz / outer_divisor`` is the rate :meth:`check` is called at."""

    def __init__(self, model: str, stall_alpha_rad: float, stall_speed_mps: float, rate_hz: int, outer_divisor: int):
        self.model = model
        self.stall_alpha_rad = stall_alpha_rad
        self.min_speed_mps = base.STALL_SPEED_FRACTION * stall_speed_mps
        self.persist_ticks = max(1, round(base.DEPARTURE_PERSIST_S * rate_hz / outer_divisor))
        self.stall_ticks = max(1, round(base.STALL_ALPHA_PERSIST_S * rate_hz / outer_divisor))
        self.departure_count = 0
        self.stall_count = 0

    def check(self, t, airspeed_mps, alpha, phi, theta, h_agl_m, gear_loaded: bool, h_sl_m) -> None:
        """One tick at time ``t`` s: airspeed m/s, angle of attack, bank and pitch rad, height
        above ground and above the origin m, whether the gear carries load."""
        vt, model = airspeed_mps, self.model
        if vt != vt or phi != phi or theta != theta or h_agl_m != h_agl_m:
            raise VehicleDiverged(Termination.DIVERGED_NAN, f"{model}: JSBSim state became NaN at t={t:.2f} s")
        if h_agl_m <= 0.0 or gear_loaded:
            raise VehicleDiverged(
                Termination.GROUND_IMPACT, f"{model}: hit the ground at t={t:.2f} s ({h_sl_m:.1f} m above the origin)"
            )
        if vt < self.min_speed_mps:
            raise VehicleDiverged(
                Termination.STALL, f"{model}: airspeed {vt:.1f} m/s, far below the stall, at t={t:.2f} s"
            )
        self.stall_count = self.stall_count + 1 if alpha > self.stall_alpha_rad else 0
        if self.stall_count >= self.stall_ticks:
            raise VehicleDiverged(
                Termination.STALL,
                f"{model}: angle of attack {math.degrees(alpha):.0f} deg beyond the stall "
                f"for {base.STALL_ALPHA_PERSIST_S:g} s at t={t:.2f} s",
            )
        departed = abs(phi) > base.DEPARTURE_BANK_RAD or abs(theta) > base.DEPARTURE_PITCH_RAD
        self.departure_count = self.departure_count + 1 if departed else 0
        if self.departure_count >= self.persist_ticks:
            raise VehicleDiverged(
                Termination.DEPARTURE,
                f"{model}: departed controlled flight at t={t:.2f} s "
                f"(bank {math.degrees(phi):.0f} deg, pitch {math.degrees(theta):.0f} deg)",
            )
