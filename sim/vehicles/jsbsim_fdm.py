"""The JSBSim adapter: the one module that imports ``jsbsim``.

Everything JSBSim-specific stays here: feet and knots, the NED frame, geodetic latitude and
longitude, compass angles (psi from north, clockwise), property strings.  Outside, a JSBSim
aircraft is a :class:`flowtrack.sim.vehicles.base.Vehicle` in SI units and the ENU world frame of
``planner.types`` (x east, y north, z up; z = 0 is the ground at the scenario origin, which is
put at sea level with flat terrain).

A :class:`JsbsimVehicle` loads the model (the project's ``aircraft/<name>/<name>.xml`` first,
then the stock models shipped with the jsbsim wheel), places it at its initial condition,
starts the engine, trims it, and flies the latest :class:`~flowtrack.planner.types.Guidance` through
:class:`flowtrack.sim.vehicles.autopilot.Autopilot`, whose gains come from ``aircraft/<name>/autopilot.toml``.
"""

from __future__ import annotations

import math
from pathlib import Path

import jsbsim
import numpy as np

from flowtrack.planner.types import Guidance, UavLimits, UavState, compass_deg_from_course, wrap_pi
from flowtrack.sim.scenario.paths import find_aircraft_file
from flowtrack.sim.vehicles import base  # the divergence criteria
from flowtrack.sim.vehicles.aircraft_data import AIRCRAFT_DIR, AircraftData, load_aircraft_data
from flowtrack.sim.vehicles.autopilot import Autopilot
from flowtrack.sim.vehicles.base import Environment, InitialCondition, Limit, Turbulence
from flowtrack.sim.vehicles.divergence import DivergenceWatch
from flowtrack.sim.vehicles.geodesy import geodetic_of_enu

M_PER_FT = 0.3048
MPS_PER_KT = 0.514444
STOCK_ROOT = Path(jsbsim.get_default_root_dir())
DEFAULT_ORIGIN_LAT_DEG = 47.0
DEFAULT_ORIGIN_LON_DEG = 8.0

# MIL-F-8785C turbulence: JSBSim's severity index (exceedance 1e-2, 1e-3, 1e-5), wind at 20 ft (15, 30, 45 kt).
_TURBULENCE = {
    Turbulence.NONE: (0, 0.0),
    Turbulence.LIGHT: (3, 15.0 * MPS_PER_KT / M_PER_FT),
    Turbulence.MODERATE: (4, 30.0 * MPS_PER_KT / M_PER_FT),
    Turbulence.SEVERE: (6, 45.0 * MPS_PER_KT / M_PER_FT),
}
_TURB_TYPE_MILSPEC = 3


class JsbsimModelError(RuntimeError):
    """A JSBSim model could not be found or loaded (the message names it and where we looked)."""


class _QuietLogger(jsbsim.FGLogger):
    """Swallows JSBSim's banner and trim chatter; keeps warnings and errors for our messages."""

    def __init__(self):
        super().__init__()
        self.level = jsbsim.LogLevel.BULK
        self.records: list[str] = []
        self._parts: list[str] = []

    def set_level(self, level):
        self.level = level
        self._parts = []

    def file_location(self, filename, line):
        self._parts.append(f"{filename}:{line}: ")

    def message(self, message):
        self._parts.append(message)

    def format(self, format):
        pass

    def flush(self):
        if self.level >= jsbsim.LogLevel.WARN and self._parts:
            self.records.append("".join(self._parts).strip())
            del self.records[:-20]
        self._parts = []


_LOGGER: _QuietLogger | None = None


def _quiet_logger() -> _QuietLogger:
    global _LOGGER
    if _LOGGER is None:
        jsbsim.FGJSBBase().debug_lvl = 0
        _LOGGER = _QuietLogger()
    jsbsim.set_logger(_LOGGER)  # thread-local in JSBSim: set it on every use
    return _LOGGER


def _project_model_file(model: str) -> Path:
    return find_aircraft_file(model, f"{model}.xml", AIRCRAFT_DIR) or AIRCRAFT_DIR / model / f"{model}.xml"


def _stock_model_file(model: str) -> Path:
    return STOCK_ROOT / "aircraft" / model / f"{model}.xml"


def known_model(model: str) -> bool:
    """Whether ``model`` is a project aircraft (``aircraft/<model>/<model>.xml``) or a stock one."""
    if not model or "/" in model or "\\" in model or model.startswith("."):
        return False
    return _project_model_file(model).is_file() or _stock_model_file(model).is_file()


def _load_fdm(model: str, rate_hz: int) -> jsbsim.FGFDMExec:
    """A fresh FGFDMExec with ``model`` loaded (project aircraft first, then stock)."""
    logger = _quiet_logger()
    logger.records.clear()
    fdm = jsbsim.FGFDMExec(None)
    project_file, stock_file = _project_model_file(model), _stock_model_file(model)
    if project_file.is_file():
        # keeps the wheel's engine/ and systems/ paths; the aircraft's own Engines/ comes first
        fdm.set_aircraft_path(str(project_file.parent.parent))
    elif not stock_file.is_file():
        raise JsbsimModelError(f"JSBSim model '{model}' not found: looked for {project_file} and {stock_file}")
    if not fdm.load_model(model):
        detail = "; ".join(logger.records[-5:]) or "no message from JSBSim"
        where = project_file if project_file.is_file() else stock_file
        raise JsbsimModelError(f"JSBSim could not load model '{model}' from {where}: {detail}")
    fdm.set_dt(1.0 / rate_hz)
    return fdm


def _trim(fdm: jsbsim.FGFDMExec, model: str) -> None:
    """Full trim, falling back to a longitudinal one (the full trim also fights the tiny
    Coriolis side force away from the equator, and can fail on it)."""
    try:
        fdm["simulation/do_simple_trim"] = 1
        return
    except jsbsim.TrimFailureError:
        pass
    fdm.run_ic()  # the failed trim can leave NaN behind
    try:
        fdm.do_trim(0)
    except jsbsim.TrimFailureError as exc:
        raise JsbsimModelError(
            f"JSBSim model '{model}' does not trim at the initial condition "
            f"(airspeed {fdm['ic/vt-fps'] * M_PER_FT:.1f} m/s, height {fdm['ic/h-sl-ft'] * M_PER_FT:.0f} m)"
        ) from exc


#: JSBSim's seeds are double properties that JSBSim turns into an unsigned int: a 64-bit seed
#: written there directly loses its high bits (and its low ones past 2^53).
JSBSIM_SEED_BITS = 31


def jsbsim_seed(seed: int) -> int:
    """The seed JSBSim gets for a scenario ``seed`` (any integer >= 0): numpy's
    ``SeedSequence(seed)`` folded to :data:`JSBSIM_SEED_BITS` bits.  A hash, not a truncation:
    seeds that differ only in high bits (2^31, 2^32, 2^53 + 1, ...) get unrelated JSBSim seeds.
    Distinct seeds collide with probability about 2^-31 per pair."""
    state = np.random.SeedSequence(int(seed)).generate_state(1, np.uint32)
    return int(state[0]) & ((1 << JSBSIM_SEED_BITS) - 1)


def _node(pm: jsbsim.FGPropertyManager, name: str) -> jsbsim.FGPropertyNode:
    """The property node ``name`` (JSBSim returns None for a property it does not have)."""
    node = pm.get_node(name)
    if node is None:
        raise RuntimeError(f"JSBSim has no property {name!r}")
    return node


def _prepare(
    model: str,
    initial: InitialCondition,
    environment: Environment,
    seed: int,
    rate_hz: int,
    origin_lat_deg: float,
    origin_lon_deg: float,
    trim: bool = True,
) -> jsbsim.FGFDMExec:
    """Load, place, start, wind, trim, then switch the turbulence on."""
    fdm = _load_fdm(model, rate_hz)
    x0, y0, z0 = (float(v) for v in initial.position_m)
    lat, lon = geodetic_of_enu(origin_lat_deg, origin_lon_deg, x0, y0)
    fdm["ic/terrain-elevation-ft"] = 0.0
    fdm["ic/lat-geod-deg"] = lat
    fdm["ic/long-gc-deg"] = lon
    fdm["ic/h-sl-ft"] = z0 / M_PER_FT
    fdm["ic/psi-true-deg"] = compass_deg_from_course(initial.course_rad)
    we, wn, wu = (float(v) for v in environment.wind_mps)
    # The IC holds its own (horizontal) wind; giving it the ground velocity = air velocity
    # (level, along the nose, at the airspeed) + wind makes the trim start with zero sideslip
    # at the commanded airspeed.  (Setting ic/vt-kts with a wind keeps a sideslip instead.)
    # vw-dir is the compass direction the air moves TO.
    fdm["ic/vw-mag-fps"] = math.hypot(we, wn) / M_PER_FT
    fdm["ic/vw-dir-deg"] = math.degrees(math.atan2(we, wn)) % 360.0
    speed = initial.speed_mps
    fdm["ic/vn-fps"] = (speed * math.sin(initial.course_rad) + wn) / M_PER_FT
    fdm["ic/ve-fps"] = (speed * math.cos(initial.course_rad) + we) / M_PER_FT
    fdm["ic/vd-fps"] = -wu / M_PER_FT
    severity, w20_fps = _TURBULENCE[Turbulence(environment.turbulence)]
    fdm["atmosphere/turb-type"] = _TURB_TYPE_MILSPEC
    fdm["atmosphere/turbulence/milspec/severity"] = 0
    fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = 0.0
    fdm["propulsion/set-running"] = -1  # before run_ic, or the trim cannot find thrust
    if not fdm.run_ic():
        raise JsbsimModelError(f"JSBSim model '{model}': run_ic failed at the initial condition")
    if trim:
        _trim(fdm, model)
    # run_ic copies the IC's wind into the atmosphere; the vertical part only exists there
    fdm["atmosphere/wind-north-fps"] = wn / M_PER_FT
    fdm["atmosphere/wind-east-fps"] = we / M_PER_FT
    fdm["atmosphere/wind-down-fps"] = -wu / M_PER_FT
    # Seeded after run_ic and the trim, just before the turbulence starts: the generators the
    # seeds create are the ones the turbulence then draws from.
    js = jsbsim_seed(seed)
    fdm["simulation/randomseed"] = js
    fdm["atmosphere/randomseed"] = js
    fdm["atmosphere/turbulence/milspec/severity"] = severity
    fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = w20_fps
    return fdm


class JsbsimVehicle:
    """A JSBSim aircraft flown by :class:`flowtrack.sim.vehicles.autopilot.Autopilot` (implements :class:`flowtrack.sim.vehicles.base.Vehicle`).

    Parameters
    ----------
    model : project aircraft (``aircraft/<model>/``) or stock JSBSim model name.
    initial : start position (ENU, m; z is the height above the origin's ground), course
        (ENU, rad; the nose is pointed along it) and true airspeed (m/s).
    environment : steady wind (velocity of the air, ENU, m/s) and turbulence level.
    seed : seeds JSBSim's random generators (turbulence).
    limits : bank and climb/dive limits the autopilot obeys.
    rate_hz : FDM and inner-loop rate (Hz).
    origin_lat_deg, origin_lon_deg : geodetic position of the ENU origin.

    Raises
    ------
    JsbsimModelError : unknown model, failed load or no trim.
    sim.aircraft_data.AircraftDataError : no or bad ``autopilot.toml``.
    """

    def __init__(
        self,
        model: str,
        initial: InitialCondition,
        environment: Environment,
        seed: int,
        limits: UavLimits,
        rate_hz: int = 120,
        origin_lat_deg: float = DEFAULT_ORIGIN_LAT_DEG,
        origin_lon_deg: float = DEFAULT_ORIGIN_LON_DEG,
    ):
        self.model = model
        self.rate_hz = int(rate_hz)
        if not known_model(model):  # before the gains, so a typo names the model, not a gains file
            _load_fdm(model, self.rate_hz)
        self.data: AircraftData = load_aircraft_data(model)
        env = self.data.envelope
        self._fdm = fdm = _prepare(model, initial, environment, seed, self.rate_hz, origin_lat_deg, origin_lon_deg)
        self._x0_m, self._y0_m = float(initial.position_m[0]), float(initial.position_m[1])
        self._dt_s = 1.0 / self.rate_hz
        self._run = fdm.run
        pm = fdm.get_property_manager()
        get = lambda name: _node(pm, name).get_double_value
        put = lambda name: _node(pm, name).set_double_value
        # bound getters/setters of cached nodes: the per-step path does no string lookups
        self._phi, self._theta, self._psi = get("attitude/phi-rad"), get("attitude/theta-rad"), get("attitude/psi-rad")
        self._p, self._q, self._r = map(get, ("velocities/p-rad_sec", "velocities/q-rad_sec", "velocities/r-rad_sec"))
        self._beta, self._alpha = get("aero/beta-rad"), get("aero/alpha-rad")
        self._vt, self._vn = get("velocities/vtrue-fps"), get("velocities/v-north-fps")
        self._ve, self._vd = get("velocities/v-east-fps"), get("velocities/v-down-fps")
        self._pn, self._pe = get("position/from-start-neu-n-ft"), get("position/from-start-neu-e-ft")
        self._h_sl, self._h_agl = get("position/h-sl-meters"), get("position/h-agl-ft")
        self._gear_fz = get("forces/fbz-gear-lbs")
        self._sim_time = get("simulation/sim-time-sec")
        self._set_elevator, self._set_aileron = put("fcs/elevator-cmd-norm"), put("fcs/aileron-cmd-norm")
        self._set_rudder, self._set_throttle = put("fcs/rudder-cmd-norm"), put("fcs/throttle-cmd-norm")
        self._get_throttle = get("fcs/throttle-cmd-norm")
        self._throttle_nodes = [
            put(f"fcs/throttle-cmd-norm[{i}]") for i in range(1, int(fdm.get_propulsion().get_num_engines()))
        ]
        self._min_speed_mps, self._max_speed_mps = env.min_speed_mps, env.max_speed_mps
        self._watch = DivergenceWatch(
            model, env.stall_alpha_rad, env.stall_speed_mps, self.rate_hz, self.data.gains.outer_divisor
        )
        trim_alpha = self._theta() - math.atan2(-self._vd(), math.hypot(self._vn(), self._ve()))
        self.autopilot = Autopilot(
            self.data.gains,
            self.rate_hz,
            max_bank_rad=limits.max_bank_rad,
            max_pitch_rad=env.max_pitch_rad,
            max_climb_rad=limits.max_climb_rad,
            max_dive_rad=limits.max_dive_rad,
            trim_throttle=self._get_throttle(),
            trim_alpha_rad=trim_alpha,
            max_alpha_rad=env.stall_alpha_rad - base.ALPHA_PROTECTION_MARGIN_RAD,
        )
        self.autopilot.set_command(initial.course_rad, 0.0, 0.0, initial.speed_mps)
        self._tick = 0
        self._outer_divisor = self.data.gains.outer_divisor

    # --- Vehicle protocol ---

    def state(self) -> UavState:
        vn, ve, vd = self._vn() * M_PER_FT, self._ve() * M_PER_FT, self._vd() * M_PER_FT
        return UavState(
            time_s=self._sim_time(),
            position_m=(self._x0_m + self._pe() * M_PER_FT, self._y0_m + self._pn() * M_PER_FT, self._h_sl()),
            velocity_mps=(ve, vn, -vd),
            airspeed_mps=self._vt() * M_PER_FT,
            course_rad=math.atan2(vn, ve),
            climb_rad=math.atan2(-vd, math.hypot(vn, ve)),
            roll_rad=self._phi(),
            pitch_rad=self._theta(),
            yaw_rad=wrap_pi(0.5 * math.pi - self._psi()),
        )

    def record_state(self, m: int, pos, vel, airspeed, course, climb, att) -> None:
        """:meth:`state` written into row ``m`` of the loop's history columns (pos, vel, att
        (n, 3); airspeed, course, climb (n,)) without building a UavState: the per-tick path."""
        vn, ve, vd = self._vn() * M_PER_FT, self._ve() * M_PER_FT, self._vd() * M_PER_FT
        pos[m, 0] = self._x0_m + self._pe() * M_PER_FT
        pos[m, 1] = self._y0_m + self._pn() * M_PER_FT
        pos[m, 2] = self._h_sl()
        vel[m, 0] = ve
        vel[m, 1] = vn
        vel[m, 2] = -vd
        airspeed[m] = self._vt() * M_PER_FT
        course[m] = math.atan2(vn, ve)
        climb[m] = math.atan2(-vd, math.hypot(vn, ve))
        att[m, 0] = self._phi()
        att[m, 1] = self._theta()
        att[m, 2] = wrap_pi(0.5 * math.pi - self._psi())

    def command(self, guidance: Guidance) -> None:
        speed = min(max(guidance.speed_mps, self._min_speed_mps), self._max_speed_mps)
        self.autopilot.set_command(guidance.course_rad, guidance.climb_rad, guidance.course_rate_rad_s, speed)

    def step(self) -> None:
        ap = self.autopilot
        if self._tick % self._outer_divisor == 0:
            self._check_and_update_outer()
            self._set_throttle(ap.throttle_norm)
            for set_throttle in self._throttle_nodes:
                set_throttle(ap.throttle_norm)
        ap.update_inner(self._phi(), self._theta(), self._p(), self._q(), self._r(), self._beta(), self._alpha())
        self._set_elevator(ap.elevator_norm)
        self._set_aileron(ap.aileron_norm)
        self._set_rudder(ap.rudder_norm)
        self._run()
        self._tick += 1

    def saturated_limits(self) -> tuple[Limit, ...]:
        # The autopilot's own commands are read as they are (``self.autopilot``); these are the
        # limits the loop reports as events.
        ap = self.autopilot
        turn = abs(ap.bank_cmd_rad) >= ap.max_bank_rad * (1.0 - 1e-6)
        throttle = ap.throttle_norm >= 1.0 - 1e-9
        return ((Limit.TURN,) if turn else ()) + ((Limit.THROTTLE,) if throttle else ())

    # --- internals ---

    def _check_and_update_outer(self) -> None:
        phi, theta, vt = self._phi(), self._theta(), self._vt() * M_PER_FT
        h_agl, gear_loaded = self._h_agl() * M_PER_FT, self._gear_fz() != 0.0
        self._watch.check(self._sim_time(), vt, self._alpha(), phi, theta, h_agl, gear_loaded, self._h_sl())
        vn, ve, vd = self._vn(), self._ve(), self._vd()
        vg = math.hypot(vn, ve)
        self.autopilot.update_outer(vt, vg * M_PER_FT, math.atan2(vn, ve), math.atan2(-vd, vg))


def trim_level(model: str, initial: InitialCondition, alpha_guess_deg: float = 0.0) -> tuple[float, float] | None:
    """(throttle, alpha_deg) of a 1-g level trim at ``initial`` (origin at 0 N, 0 E), or None
    if it does not trim with the throttle and elevator inside their travel.  The trim starts
    from ``alpha_guess_deg``."""
    try:
        fdm = _prepare(model, initial, Environment(), 0, 120, 0.0, 0.0, trim=False)
        fdm["ic/alpha-deg"] = alpha_guess_deg
        fdm.run_ic()
        fdm.do_trim(0)
    except (JsbsimModelError, jsbsim.TrimFailureError):
        return None
    throttle, alpha = fdm["fcs/throttle-cmd-norm"], fdm["aero/alpha-deg"]
    elevator = fdm["fcs/pitch-trim-cmd-norm"] + fdm["fcs/elevator-cmd-norm"]
    if not (0.0 <= throttle <= 1.0 - 1e-6 and abs(elevator) < 1.0 - 1e-6) or alpha != alpha:
        return None
    return throttle, alpha


def bare_stepper(model: str, initial: InitialCondition, rate_hz: int):
    """The ``run`` method of a trimmed FDM with no autopilot: for measuring JSBSim's own speed."""
    return _prepare(model, initial, Environment(), 0, rate_hz, DEFAULT_ORIGIN_LAT_DEG, DEFAULT_ORIGIN_LON_DEG).run
