"""The optimiser block of the planner's configuration: the receding-horizon choice of the IFDS
coefficients, each field with its ``[planner]`` key metadata (:mod:`flowtrack.planner.config`
composes it with the other blocks)."""

from __future__ import annotations

from dataclasses import dataclass

from flowtrack.planner.config_keys import (
    LENGTH,
    MAX_COUNT,
    MAX_STEP_S,
    MAX_STEPS,
    MAX_WEIGHT,
    MIN_STEP_S,
    OPTIMISER_DOC,
    WEIGHT,
    key,
)
from flowtrack.planner.types import HorizonMode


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
        doc=OPTIMISER_DOC + "it chooses coefficients for at most this many nearest obstacles in range; the "
        "others keep `rho0`, `sigma0`, `theta_deg`",
    )
    horizon_mode: HorizonMode = key(
        "horizon_mode",
        HorizonMode.VARYING,
        doc=OPTIMISER_DOC
        + '`"varying"` sets the horizon by the encounter rule; `"fixed"` uses `horizon_max_steps` every cycle',
    )
    horizon_min_steps: int = key(
        "horizon_min_steps",
        5,
        ge=1,
        le=MAX_STEPS,
        doc=OPTIMISER_DOC + "fewest look-ahead steps of a candidate path. The horizon varies each cycle: it "
        "runs on past the last obstacle the default path meets (docs/method.md §6.3)",
    )
    horizon_max_steps: int = key(
        "horizon_max_steps",
        30,
        ge=1,
        le=MAX_STEPS,
        at_least="horizon_min_steps",
        doc=OPTIMISER_DOC + "most look-ahead steps",
    )
    horizon_step_s: float = key(
        "horizon_step_s",
        0.5,
        unit="s",
        ge=MIN_STEP_S,
        le=MAX_STEP_S,
        doc=OPTIMISER_DOC + "time step of the look-ahead (so the look-ahead spans between `horizon_min_steps` "
        "and `horizon_max_steps` times this). Also the spacing of the predicted target path in recordings",
    )
    pso_particles: int = key(
        "pso_particles", 16, ge=2, le=MAX_COUNT, doc=OPTIMISER_DOC + "swarm size of its particle-swarm search"
    )
    pso_iterations: int = key(
        "pso_iterations",
        12,
        ge=1,
        le=MAX_COUNT,
        doc=OPTIMISER_DOC
        + "most iterations of the swarm per full optimisation (fewer when `optimizer_work_budget` runs out)",
    )
    work_budget: int = key(
        "optimizer_work_budget",
        3000,
        ge=1,
        le=10_000_000,
        doc=OPTIMISER_DOC + "work units (one look-ahead step of one obstacle or of the UAV) the swarm may "
        "spend per full optimisation; the whole optimisation spends at most "
        "`optimizer_budget_factor` times this; bounds the planning time",
    )
    refine_iterations: int = key(
        "optimizer_refine_iterations",
        12,
        ge=0,
        le=MAX_COUNT,
        doc=OPTIMISER_DOC + "most iterations of the compass search that refines the swarm's best (fewer when "
        "the budget runs out); 0 turns it off",
    )
    period_s: float = key(
        "optimizer_period_s",
        1.5,
        unit="s",
        ge=MIN_STEP_S,
        le=MAX_STEP_S,
        doc=OPTIMISER_DOC + "a full optimisation at most this often while the active obstacles stay the "
        "same; in between the held choice is re-scored against the defaults",
    )
    weight_track: float = key(
        "weight_track",
        10.0,
        **WEIGHT,
        doc=OPTIMISER_DOC + "weight of the tracking cost (distance from the standoff circle and height along "
        "the candidate path); 10 was measured to cut the mean standoff error over the obstacle "
        "scenarios by a quarter against 1 without losing clearance (README, ablation)",
    )
    weight_avoid: float = key(
        "weight_avoid", 10.0, **WEIGHT, doc=OPTIMISER_DOC + "weight of the obstacle-proximity and collision cost"
    )
    weight_altitude: float = key(
        "weight_altitude",
        10.0,
        **WEIGHT,
        doc=OPTIMISER_DOC + "weight of the cost of leaving the altitude band `min_altitude_m` to `max_altitude_m`",
    )
    weight_smooth: float = key(
        "weight_smooth",
        0.1,
        **WEIGHT,
        doc=OPTIMISER_DOC + "weight of the cost of course and climb changes (a smoother path)",
    )
    avoid_shell_m: float = key(
        "avoid_shell_m",
        25.0,
        **LENGTH,
        doc=OPTIMISER_DOC + "width (m) of the shell outside each inflated obstacle in which the avoidance cost "
        "grows; wider keeps more clearance and tracks less closely (docs/method.md §6.5 has the "
        "sweep that chose 25 m)",
    )
    horizon_reach_m: float = key(
        "horizon_reach_m",
        25.0,
        **LENGTH,
        doc=OPTIMISER_DOC + "the horizon rule's reach (m): the horizon runs on past an obstacle the "
        "default path passes within this distance of its inflated surface (docs/method.md §6.3). "
        "Before this key the rule used `avoid_shell_m` (25 m) here",
    )
    defaults_after_loss: bool = key(
        "optimizer_defaults_after_loss",
        False,
        doc=OPTIMISER_DOC + "when the held choice loses its re-score against the defaults, fly the "
        "defaults until the hold's `optimizer_period_s` ends instead of optimising at once (a sharp "
        "optimum that grazes a thin shell loses again a cycle after it is found; docs/method.md §11.3)",
    )
    influence_min: float = key(
        "optimizer_influence_min",
        0.02,
        ge=0.0,
        le=1.0,
        doc=OPTIMISER_DOC + "an obstacle is optimised only if it bends the default (or last) rollout's flow by "
        "at least this fraction of the UAV's speed (docs/method.md §6.2)",
    )
    relevance_min: float = key(
        "optimizer_relevance_min",
        0.005,
        ge=0.0,
        le=1.0,
        doc=OPTIMISER_DOC + "between full optimisations, obstacles bending the default and last rollouts by less "
        "than this fraction of the UAV's speed are left out of the held choice's re-scoring (§6.2)",
    )
    hysteresis_share: float = key(
        "optimizer_hysteresis_share",
        0.05,
        ge=0.0,
        le=1.0,
        doc=OPTIMISER_DOC + "last cycle's optimum is kept unless the new best improves on it by more than this "
        "share of the new best's gain over the defaults (§6.6)",
    )
    screen_samples: int = key(
        "optimizer_screen_samples",
        32,
        ge=0,
        le=MAX_COUNT,
        doc=OPTIMISER_DOC + "Latin-hypercube points scored before the swarm, besides each optimised obstacle's "
        "fixed points; 0 turns the screen off (§6.6)",
    )
    screen_seeds: int = key(
        "optimizer_screen_seeds",
        8,
        ge=0,
        le=MAX_COUNT,
        doc=OPTIMISER_DOC + "the best this many screened points seed the swarm, besides the last optimum and the "
        "defaults (§6.6)",
    )
    fixed_points_fit: float = key(
        "optimizer_fixed_points_fit",
        1.5,
        ge=0.0,
        le=MAX_WEIGHT,
        doc=OPTIMISER_DOC + "the screen's fixed points beyond the corners are scored only while the least a full "
        "optimisation then flies stays within this many of its work budgets (§6.6)",
    )
    pso_min_iterations: int = key(
        "pso_min_iterations",
        2,
        ge=1,
        le=MAX_COUNT,
        doc=OPTIMISER_DOC
        + "fewest swarm iterations of a full optimisation, however small `optimizer_work_budget` (§6.6)",
    )
    refine_step: float = key(
        "optimizer_refine_step",
        0.25,
        gt=0.0,
        le=1.0,
        doc=OPTIMISER_DOC + "first step of the compass refinement, as a fraction of each variable's range (§6.6)",
    )
    budget_factor: int = key(
        "optimizer_budget_factor",
        8,
        ge=1,
        le=MAX_COUNT,
        doc=OPTIMISER_DOC + "a full optimisation (screen, swarm and refinement) spends at most this many times "
        "`optimizer_work_budget`, plus one refinement iteration of the swarm's best (§6.6)",
    )
