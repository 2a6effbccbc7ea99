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

from flowtrack.planner.config_keys import KeyField, key
from flowtrack.planner.types import (
    Avoidance,
    CostWeights,
    HorizonMode,
    LgvfMode,
    LgvfParams,
    MotionModel,
    Orbit,
    StepLimits,
    UavLimits,
)

# Ranges shared by several keys (the scenario loader's limits, docs/scenario-format.md "Limits":
# beyond them the planner's arithmetic overflows, stalls or exhausts memory).
MIN_LENGTH_M, MAX_LENGTH_M = 0.01, 1e6
MIN_RATE_HZ, MAX_RATE_HZ = 1e-3, 10_000
MIN_STEP_S, MAX_STEP_S = 1e-3, 10.0
MAX_COEFFICIENT = 100.0
MAX_WEIGHT = 1e6
MAX_STEPS = 1000
MAX_COUNT = 1000


_DEG = dict(unit="deg", to_field=math.radians, from_field=math.degrees)
_LENGTH = dict(unit="m", ge=MIN_LENGTH_M, le=MAX_LENGTH_M)
_WEIGHT = dict(ge=0.0, le=MAX_WEIGHT)
_OPT = "used by the receding-horizon optimiser: "


@dataclass(frozen=True, slots=True)
class TrackingConfig:
    """The loiter around the target and the guidance field that flies it (docs/method.md §3, §7)."""

    standoff_radius_m: float = key(
        "standoff_radius_m", kind="number", **_LENGTH, doc="r_d: radius of the loiter circle around the target"
    )
    standoff_height_m: float = key(
        "standoff_height_m", kind="number", **_LENGTH, doc="h*: desired height above the target"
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
        **_DEG,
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
    sensing_range_m: float = key(
        "sensing_range_m",
        400.0,
        **_LENGTH,
        doc="an obstacle takes part in avoidance only when the planner's (inflated) obstacle is "
        "within this distance of the UAV",
    )


@dataclass(frozen=True, slots=True)
class OptimiserConfig:
    """The receding-horizon choice of the IFDS coefficients (docs/method.md §6)."""

    enabled: bool = key(
        "optimize",
        True,
        doc="`false`: the IFDS coefficients stay at `rho0`, `sigma0`, `theta_deg`; no receding-horizon optimisation",
    )
    max_active_obstacles: int = key(
        "max_active_obstacles",
        3,
        ge=1,
        le=100,
        doc=_OPT + "it chooses coefficients for at most this many nearest obstacles in range; the "
        "others keep `rho0`, `sigma0`, `theta_deg`",
    )
    horizon_mode: HorizonMode = key(
        "horizon_mode",
        HorizonMode.VARYING,
        doc=_OPT + '`"varying"` sets the horizon by the encounter rule; `"fixed"` uses `horizon_max_steps` every cycle',
    )
    horizon_min_steps: int = key(
        "horizon_min_steps",
        5,
        ge=1,
        le=MAX_STEPS,
        doc=_OPT + "fewest look-ahead steps of a candidate path. The horizon varies each cycle: it "
        "runs on past the last obstacle the default path meets (docs/method.md §6.3)",
    )
    horizon_max_steps: int = key(
        "horizon_max_steps", 30, ge=1, le=MAX_STEPS, at_least="horizon_min_steps", doc=_OPT + "most look-ahead steps"
    )
    horizon_step_s: float = key(
        "horizon_step_s",
        0.5,
        unit="s",
        ge=MIN_STEP_S,
        le=MAX_STEP_S,
        doc=_OPT + "time step of the look-ahead (so the look-ahead spans between `horizon_min_steps` "
        "and `horizon_max_steps` times this). Also the spacing of the predicted target path in recordings",
    )
    pso_particles: int = key(
        "pso_particles", 16, ge=2, le=MAX_COUNT, doc=_OPT + "swarm size of its particle-swarm search"
    )
    pso_iterations: int = key(
        "pso_iterations",
        12,
        ge=1,
        le=MAX_COUNT,
        doc=_OPT + "most iterations of the swarm per full optimisation (fewer when `optimizer_work_budget` runs out)",
    )
    work_budget: int = key(
        "optimizer_work_budget",
        3000,
        ge=1,
        le=10_000_000,
        doc=_OPT + "work units (one look-ahead step of one obstacle or of the UAV) the swarm may "
        "spend per full optimisation; the whole optimisation spends at most "
        "`optimizer_budget_factor` times this; bounds the planning time",
    )
    refine_iterations: int = key(
        "optimizer_refine_iterations",
        12,
        ge=0,
        le=MAX_COUNT,
        doc=_OPT + "most iterations of the compass search that refines the swarm's best (fewer when "
        "the budget runs out); 0 turns it off",
    )
    period_s: float = key(
        "optimizer_period_s",
        1.5,
        unit="s",
        ge=MIN_STEP_S,
        le=MAX_STEP_S,
        doc=_OPT + "a full optimisation at most this often while the active obstacles stay the "
        "same; in between the held choice is re-scored against the defaults",
    )
    weight_track: float = key(
        "weight_track",
        10.0,
        **_WEIGHT,
        doc=_OPT + "weight of the tracking cost (distance from the standoff circle and height along "
        "the candidate path); 10 was measured to cut the mean standoff error over the obstacle "
        "scenarios by a quarter against 1 without losing clearance (README, ablation)",
    )
    weight_avoid: float = key(
        "weight_avoid", 10.0, **_WEIGHT, doc=_OPT + "weight of the obstacle-proximity and collision cost"
    )
    weight_altitude: float = key(
        "weight_altitude",
        10.0,
        **_WEIGHT,
        doc=_OPT + "weight of the cost of leaving the altitude band `min_altitude_m` to `max_altitude_m`",
    )
    weight_smooth: float = key(
        "weight_smooth", 0.1, **_WEIGHT, doc=_OPT + "weight of the cost of course and climb changes (a smoother path)"
    )
    avoid_shell_m: float = key(
        "avoid_shell_m",
        25.0,
        **_LENGTH,
        doc=_OPT + "width (m) of the shell outside each inflated obstacle in which the avoidance cost "
        "grows; wider keeps more clearance and tracks less closely (docs/method.md §6.5 has the "
        "sweep that chose 25 m). Also the gap of the horizon rule",
    )
    influence_min: float = key(
        "optimizer_influence_min",
        0.02,
        ge=0.0,
        le=1.0,
        doc=_OPT + "an obstacle is optimised only if it bends the default (or last) rollout's flow by "
        "at least this fraction of the UAV's speed (docs/method.md §6.2)",
    )
    relevance_min: float = key(
        "optimizer_relevance_min",
        0.005,
        ge=0.0,
        le=1.0,
        doc=_OPT + "between full optimisations, obstacles bending the default and last rollouts by less "
        "than this fraction of the UAV's speed are left out of the held choice's re-scoring (§6.2)",
    )
    hysteresis_share: float = key(
        "optimizer_hysteresis_share",
        0.05,
        ge=0.0,
        le=1.0,
        doc=_OPT + "last cycle's optimum is kept unless the new best improves on it by more than this "
        "share of the new best's gain over the defaults (§6.6)",
    )
    screen_samples: int = key(
        "optimizer_screen_samples",
        32,
        ge=0,
        le=MAX_COUNT,
        doc=_OPT + "Latin-hypercube points scored before the swarm, besides each optimised obstacle's "
        "fixed points; 0 turns the screen off (§6.6)",
    )
    screen_seeds: int = key(
        "optimizer_screen_seeds",
        8,
        ge=0,
        le=MAX_COUNT,
        doc=_OPT + "the best this many screened points seed the swarm, besides the last optimum and the "
        "defaults (§6.6)",
    )
    fixed_points_fit: float = key(
        "optimizer_fixed_points_fit",
        1.5,
        ge=0.0,
        le=MAX_WEIGHT,
        doc=_OPT + "the screen's fixed points beyond the corners are scored only while the least a full "
        "optimisation then flies stays within this many of its work budgets (§6.6)",
    )
    pso_min_iterations: int = key(
        "pso_min_iterations",
        2,
        ge=1,
        le=MAX_COUNT,
        doc=_OPT + "fewest swarm iterations of a full optimisation, however small `optimizer_work_budget` (§6.6)",
    )
    refine_step: float = key(
        "optimizer_refine_step",
        0.25,
        gt=0.0,
        le=1.0,
        doc=_OPT + "first step of the compass refinement, as a fraction of each variable's range (§6.6)",
    )
    budget_factor: int = key(
        "optimizer_budget_factor",
        8,
        ge=1,
        le=MAX_COUNT,
        doc=_OPT + "a full optimisation (screen, swarm and refinement) spends at most this many times "
        "`optimizer_work_budget`, plus one refinement iteration of the swarm's best (§6.6)",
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
        **_DEG,
        doc="an escape turn commands the course this far ahead of the UAV's own on the turn's side "
        "(enough to hold the course loops at the full turn rate through a planner cycle; §6.7)",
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
        values = {**(keys or {}), **more}
        blocks: dict[str, dict[str, Any]] = {name: {} for name in BLOCKS}
        for name, value in values.items():
            kf = _key_field(name)
            blocks[kf.block][kf.field] = kf.field_value(value)
        return cls(**{name: BLOCKS[name](**kw) for name, kw in blocks.items()})

    def with_keys(self, keys: Mapping[str, Any] | None = None, /, **more: Any) -> "PlannerConfig":
        """This configuration with some ``[planner]`` keys changed (TOML units, as :meth:`from_keys`)."""
        changes: dict[str, dict[str, Any]] = {}
        for name, value in {**(keys or {}), **more}.items():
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


_FIELDS_WITHOUT_KEY: dict[str, KeyField] = {kf.field: kf for kf in key_fields() if kf.key.name is None}


def _key_field(name: str) -> KeyField:
    """The field of ``[planner]`` key ``name`` (or of a field set from elsewhere: ``fix_noise_m``)."""
    kf = PLANNER_KEYS.get(name) or _FIELDS_WITHOUT_KEY.get(name)
    if kf is None:
        raise KeyError(f"{name!r} is not a planner key")
    return kf
