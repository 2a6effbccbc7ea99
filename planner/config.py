"""The planner's configuration: five frozen blocks, every field carrying its own metadata.

:class:`PlannerConfig` is composed of :class:`TrackingConfig` (the loiter and the guidance
field), :class:`EstimationConfig` (the target and threat EKF), :class:`AvoidanceConfig` (the
IFDS), :class:`OptimiserConfig` (the receding-horizon optimisation) and :class:`GuardConfig`
(the turn-feasibility guard): ``config.avoidance.rho0``, ``config.optimiser.horizon_max_steps``.

Each field's :class:`Key` (``dataclasses.fields(block)[i].metadata["key"]``) names its flat
``[planner]`` TOML key (the scenario files' keys: ``rho0``, ``optimizer_period_s``, ...), its
kind, unit, range and a one-line doc.  That metadata is the only place a key is spelled: the
scenario loader validates the ``[planner]`` table from it (so ``--set planner.<key>=...`` and
``--grid`` obey the same rules), and ``python -m flowtrack.planner.config`` prints the key table
of docs/scenario-format.md (:mod:`flowtrack.planner.config_table`; a test keeps the two equal).
Values inside the code are SI and radians; a key in degrees (``theta_deg``) converts on the way
in (:attr:`Key.to_field`).

The kernel records (tan γ_c, :class:`~flowtrack.planner.types.LgvfParams`, the rollout's
:class:`~flowtrack.planner.types.StepLimits` and :class:`~flowtrack.planner.types.CostWeights`)
are derived once, when a planner is built: :meth:`PlannerConfig.records`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Iterator, Mapping

from flowtrack.planner.config_keys import (
    DEGREES,
    LENGTH,
    MAX_COEFFICIENT,
    MAX_LENGTH_M,
    MAX_RATE_HZ,
    MAX_STEP_S,
    MIN_RATE_HZ,
    MIN_STEP_S,
    KeyField,
    key,
)
from flowtrack.planner.optimiser_config import OptimiserConfig
from flowtrack.planner.profiles import PROFILE_KEYS, Profile, profile_doc, profile_of
from flowtrack.planner.types import (
    Avoidance,
    CostWeights,
    LgvfMode,
    LgvfParams,
    MotionModel,
    Orbit,
    StepLimits,
    UavLimits,
)


@dataclass(frozen=True, slots=True)
class TrackingConfig:
    """The loiter around the target and the guidance field that flies it (docs/method.md §3, §7),
    and the profile the other keys' defaults come from (:mod:`flowtrack.planner.profiles`)."""

    standoff_radius_m: float = key(
        "standoff_radius_m", kind="number", **LENGTH, doc="r_d: radius of the loiter circle around the target"
    )
    standoff_height_m: float = key(
        "standoff_height_m", kind="number", **LENGTH, doc="h*: desired height above the target"
    )
    orbit: Orbit = key(
        "orbit", Orbit.CCW, doc="direction of the loiter seen from above: counter-clockwise or clockwise"
    )
    rate_hz: float = key(
        "rate_hz",
        10.0,
        unit="Hz",
        ge=MIN_RATE_HZ,
        le=MAX_RATE_HZ,
        note="must divide `uav.rate_hz`",
        doc="planning cycles per second",
    )
    height_scale_m: float = key(
        "height_scale_m",
        40.0,
        unit="m",
        ge=0.1,
        le=1e4,
        doc="H_s: the height error at which the climb command of the guidance field reaches "
        "tanh(1) ≈ 0.76 of its largest value (set by `max_climb_deg`, `max_dive_deg`). Smaller "
        "values correct height errors more sharply",
    )
    lgvf_mode: LgvfMode = key(
        "lgvf_mode",
        LgvfMode.THREE_D,
        doc='the guidance field that circles the target: `"3d"` steers course and climb together '
        'from the height error; `"2d"` steers the course with the planar field and holds the '
        "height with a separate climb law (climb proportional to the height error over "
        "`height_scale_m`, saturating at the climb limit)",
    )
    feedforward_step_s: float = key(
        "feedforward_step_s",
        0.5,
        unit="s",
        ge=MIN_STEP_S,
        le=MAX_STEP_S,
        doc="look-ahead of the course-rate feed-forward: the commanded turn rate is the change of the "
        "flow's course over this step down the flow, divided by it (docs/method.md §7)",
    )
    profile: Profile = key("profile", Profile.PAPER, doc=profile_doc())


@dataclass(frozen=True, slots=True)
class EstimationConfig:
    """The target's EKF and the moving obstacles' (docs/method.md §2)."""

    ekf_model: MotionModel = key(
        "ekf_model",
        MotionModel.CONSTANT_VELOCITY,
        doc='motion model of the target\'s estimator: `"cv"` constant velocity, `"ct"` '
        "coordinated turn (better for turning targets). Moving obstacles always use constant velocity",
    )
    ekf_accel_noise_mps2: float = key(
        "ekf_accel_noise_mps2",
        0.5,
        unit="m/s²",
        ge=1e-3,
        le=1e3,
        doc="how much unmodelled acceleration the estimators allow the target and the moving "
        "obstacles (standard deviation of the process noise). Larger follows manoeuvres faster "
        "but smooths noise less",
    )
    fix_noise_m: float = key(
        None,
        5.0,
        unit="m",
        source="sensor.position_noise_m",
        doc="the sensor's per-axis fix noise, the EKF's R (floored at 0.1 m)",
    )


@dataclass(frozen=True, slots=True)
class AvoidanceConfig:
    """The IFDS that bends the guidance flow around obstacles (docs/method.md §4)."""

    law: Avoidance = key(
        "avoidance", Avoidance.IFDS, doc='`"none"` ignores every obstacle (the pure LGVF, for comparison)'
    )
    rho0: float = key(
        "rho0",
        1.0,
        gt=0.0,
        le=MAX_COEFFICIENT,
        doc="ρ0, repulsive reaction coefficient: larger reacts earlier and keeps more clearance. "
        "The fixed value, or the optimiser's starting value",
    )
    sigma0: float = key(
        "sigma0",
        1.0,
        ge=0.0,
        le=MAX_COEFFICIENT,
        doc="σ0, tangential reaction coefficient: larger slides more strongly along the obstacle "
        "surface. Fixed value or starting value",
    )
    theta_rad: float = key(
        "theta_deg",
        0.0,
        ge=-180.0,
        le=180.0,
        **DEGREES,
        doc="θ, direction of the tangential flow around an obstacle: 0 goes round it horizontally, "
        "±90 over or under. Fixed value or starting value",
    )
    safety_margin_m: float = key(
        "safety_margin_m",
        10.0,
        unit="m",
        ge=0.0,
        le=MAX_LENGTH_M,
        doc="the planner inflates every obstacle by this much for itself; the true obstacle is not "
        "changed (clearance is still measured to the true surface)",
    )
    moving_margin_m: float = key(
        "moving_margin_m",
        0.0,
        unit="m",
        ge=0.0,
        le=MAX_LENGTH_M,
        doc="a moving obstacle is inflated by this much more than `safety_margin_m`: room for the "
        "error of its predicted position, which the planner only knows from noisy fixes "
        "(docs/method.md §11.3)",
    )
    turn_radius_margin_m: float = key(
        "turn_radius_margin_m",
        0.0,
        unit="m",
        ge=0.0,
        le=MAX_LENGTH_M,
        doc="a static sphere, ellipsoid or superellipsoid whose horizontal half-width plus "
        "`safety_margin_m` is less than the UAV's turn radius (speed over its largest turn rate) "
        "is inflated by up to this much more, as far as that turn radius: a flow bent round so "
        "narrow a body is tighter than the UAV can turn (docs/method.md §11.4)",
    )
    sensing_range_m: float = key(
        "sensing_range_m",
        400.0,
        **LENGTH,
        doc="an obstacle takes part in avoidance only when the planner's (inflated) obstacle is "
        "within this distance of the UAV",
    )


@dataclass(frozen=True, slots=True)
class GuardConfig:
    """The turn-feasibility guard after the IFDS (docs/method.md §6.7)."""

    enabled: bool = key(
        "turn_guard",
        True,
        doc="after the obstacle avoidance each cycle, look ahead about 1.5 times the time the UAV "
        "needs to turn 90° and, if following the avoidance flow at the UAV's turn and climb "
        "limits would enter an inflated obstacle, command a full-rate escape turn instead (the "
        "shortest one that keeps clear). Works with fixed and optimised coefficients; `false` "
        "flies the avoidance flow alone",
    )
    escape_lead_rad: float = key(
        "escape_lead_deg",
        math.pi / 4,
        gt=0.0,
        le=180.0,
        **DEGREES,
        doc="an escape turn commands the course this far ahead of the UAV's own on the turn's side "
        "(enough to hold the course loops at the full turn rate through a planner cycle; §6.7)",
    )
    roll_s: float = key(
        "turn_guard_roll_s",
        0.0,
        unit="s",
        ge=0.0,
        le=MAX_STEP_S,
        doc="the time the guard's look-ahead takes to reach the full turn rate from the UAV's own "
        "turn rate now (its bank): the look-ahead's turn rate ramps instead of jumping, so a late "
        "sharp bend that a fixed-wing aircraft cannot bank into in time counts as unsafe "
        "(docs/method.md §6.7). 0 turns at once, as a point mass",
    )
    holds_coefficients: bool = key(
        "turn_guard_holds_coefficients",
        False,
        doc="while the guard flies an escape turn that clears its look-ahead, the IFDS coefficients "
        "stay those the escape was chosen against (no optimisation until it ends): an escape is a "
        "turn and then the flow of those coefficients, and a new optimum can send the flow round "
        "the other side (docs/method.md §11.3)",
    )


#: The blocks of :class:`PlannerConfig`, in the order of the key table.
BLOCKS: dict[str, type] = {
    "tracking": TrackingConfig,
    "estimation": EstimationConfig,
    "avoidance": AvoidanceConfig,
    "optimiser": OptimiserConfig,
    "guard": GuardConfig,
}


def key_fields() -> Iterator[KeyField]:
    """Every field of every block, in table order (blocks in :data:`BLOCKS` order)."""
    for block, cls in BLOCKS.items():
        for f in dataclasses.fields(cls):
            yield KeyField(block, f.name, f.metadata["key"], f.default)


#: The ``[planner]`` keys (TOML name → field), in table order.
PLANNER_KEYS: dict[str, KeyField] = {kf.key.name: kf for kf in key_fields() if kf.key.name is not None}


@dataclass(frozen=True, slots=True)
class PlannerRecords:
    """What the kernels take, derived once from a configuration and the UAV's limits.

    ``gamma_c`` γ_c = min(γ_climb, γ_dive) rad, ``tan_gc`` its tangent, ``orbit_sign`` σ (+1 CCW);
    ``lgvf`` the field's settings; ``step`` the optimiser's rollout step (dt = horizon_step_s);
    ``weights`` the rollout cost's weights with Δγ_max = γ_climb + γ_dive.
    """

    gamma_c: float
    tan_gc: float
    orbit_sign: float
    lgvf: LgvfParams
    step: StepLimits
    weights: CostWeights


@dataclass(frozen=True, slots=True)
class PlannerConfig:
    """Planner settings (the scenario's ``[planner]`` table), in five blocks.

    Build one from TOML keys with :meth:`from_keys` (``PlannerConfig.from_keys(standoff_radius_m=150.0,
    standoff_height_m=100.0, optimize=False)``), change keys with :meth:`with_keys`.
    """

    tracking: TrackingConfig
    estimation: EstimationConfig = field(default_factory=EstimationConfig)
    avoidance: AvoidanceConfig = field(default_factory=AvoidanceConfig)
    optimiser: OptimiserConfig = field(default_factory=OptimiserConfig)
    guard: GuardConfig = field(default_factory=GuardConfig)

    @classmethod
    def from_keys(cls, keys: Mapping[str, Any] | None = None, /, **more: Any) -> "PlannerConfig":
        """A configuration from ``[planner]`` keys in their TOML units (``theta_deg`` in degrees),
        and ``fix_noise_m`` (the sensor's); the rest at their defaults.  The values are taken as
        given: the scenario loader is what checks them."""
        values = _with_profile({**(keys or {}), **more})
        blocks: dict[str, dict[str, Any]] = {name: {} for name in BLOCKS}
        for name, value in values.items():
            kf = _key_field(name)
            blocks[kf.block][kf.field] = kf.field_value(value)
        return cls(**{name: BLOCKS[name](**kw) for name, kw in blocks.items()})

    def with_keys(self, keys: Mapping[str, Any] | None = None, /, **more: Any) -> "PlannerConfig":
        """This configuration with some ``[planner]`` keys changed (TOML units, as :meth:`from_keys`;
        a ``profile`` among them also sets the keys of that profile that are not among them)."""
        changes: dict[str, dict[str, Any]] = {}
        for name, value in _with_profile({**(keys or {}), **more}).items():
            kf = _key_field(name)
            changes.setdefault(kf.block, {})[kf.field] = kf.field_value(value)
        return dataclasses.replace(
            self, **{b: dataclasses.replace(getattr(self, b), **kw) for b, kw in changes.items()}
        )

    def key_value(self, name: str) -> Any:
        """The value of ``[planner]`` key ``name`` in its TOML unit (``theta_deg`` in degrees)."""
        kf = PLANNER_KEYS[name]
        value = getattr(getattr(self, kf.block), kf.field)
        return kf.key.from_field(value) if kf.key.from_field else value

    @staticmethod
    def key_default(name: str) -> Any:
        """The default of ``[planner]`` key ``name`` in the field's unit (KeyError: no such key)."""
        return PLANNER_KEYS[name].default

    def records(self, limits: UavLimits) -> PlannerRecords:
        """The kernel records of this configuration for a UAV of ``limits`` (built once, when the
        planner is built; each value converted as the kernels take it)."""
        t, o = self.tracking, self.optimiser
        gamma_c = min(limits.max_climb_rad, limits.max_dive_rad)
        tan_gc = math.tan(gamma_c)
        orbit_sign = t.orbit.sign
        dt = float(o.horizon_step_s)
        step = StepLimits(
            float(limits.speed_mps),
            dt,
            float(limits.max_turn_rate_rad_s * dt),
            float(limits.max_climb_rad),
            float(limits.max_dive_rad),
            float(limits.min_altitude_m),
            float(limits.max_altitude_m),
        )
        lgvf = LgvfParams(
            float(t.standoff_radius_m),
            float(t.standoff_height_m),
            float(t.height_scale_m),
            tan_gc,
            orbit_sign,
            t.lgvf_mode.code,
        )
        weights = CostWeights(
            float(o.weight_track),
            float(o.weight_avoid),
            float(o.weight_altitude),
            float(o.weight_smooth),
            float(limits.max_climb_rad) + float(limits.max_dive_rad),
        )
        return PlannerRecords(gamma_c, tan_gc, orbit_sign, lgvf, step, weights)


def profile_defaults(profile: Profile | str) -> dict[str, Any]:
    """The TOML values ``profile`` gives every key some profile sets: its own, else the key's
    default (so ``"paper"`` resets what ``"tight"`` moved).  ValueError for an unknown name."""
    chosen = PROFILE_KEYS[profile_of(profile)]
    names = dict.fromkeys(k for keys in PROFILE_KEYS.values() for k in keys)
    return {k: chosen[k] if k in chosen else PLANNER_KEYS[k].toml_default() for k in names}


def _with_profile(values: dict[str, Any]) -> dict[str, Any]:
    """``values`` with its profile's keys under it (the keys in ``values`` win)."""
    if "profile" not in values:
        return values
    return {**profile_defaults(values["profile"]), **values}


_FIELDS_WITHOUT_KEY: dict[str, KeyField] = {kf.field: kf for kf in key_fields() if kf.key.name is None}


def _key_field(name: str) -> KeyField:
    """The field of ``[planner]`` key ``name`` (or of a field set from elsewhere: ``fix_noise_m``)."""
    kf = PLANNER_KEYS.get(name) or _FIELDS_WITHOUT_KEY.get(name)
    if kf is None:
        raise KeyError(f"{name!r} is not a planner key")
    return kf
