"""Varying receding-horizon optimisation of the IFDS reaction coefficients (docs/method.md §6, §7).

Once per planning cycle with at least one active obstacle the :class:`RecedingHorizonOptimizer`

1. sets the horizon N_k from the encounter along the default rollout (:func:`encounter_horizon`);
2. predicts the target over the horizon with its EKF and the obstacles as c + v t;
3. rolls the UAV out from its current state for a batch of candidate coefficient sets
   (numba kernel :func:`rollout`: LGVF → IFDS → turn-rate, climb/dive and altitude limits of
   docs/method.md §5, constant speed V0);
4. scores every rollout (:func:`tracking_cost`, :func:`avoidance_cost`,
   :func:`altitude_cost`, :func:`smoothness_cost`, weighted by the config);
5. minimises the cost over (ρ0, σ0, θ) of the ``max_active_obstacles`` most relevant active
   obstacles: a Latin-hypercube screen seeds a warm-started, deterministically seeded PSO
   (:func:`pso_minimize`), whose best, warm and other-side particles a compass search refines
   (docs/method.md §6.6; its convergence is measured by ``flowtrack optgap``).

Symbols (docs/method.md §5, §6)
--------------------------
=============  ====================  ======  ==============================================
symbol         code                  unit    meaning
=============  ====================  ======  ==============================================
N_k            ``n_steps``           –       horizon length (steps of Δt) this cycle
Δt             ``dt``                s       rollout step (``horizon_step_s``)
V0             ``V0``                m/s     UAV speed
P̃_j            ``path[j]``           m       rolled-out UAV position, j = 0..N (row 0 = now)
ψ_j, γ_j       ``courses``/``climbs``rad     rolled-out course and climb angle
Δψ_max         ``dpsi_max``          rad     turn per step, ω_max Δt
γ_c+, γ_d-     ``gam_climb/gam_dive`` rad    climb and dive limits (both positive)
H_min, H_max   ``h_min``/``h_max``   m       altitude band
P̂_T, v̂_T       ``tpos``/``tvel``     m, m/s  predicted target at t_j = j Δt (row j)
r_d, h*, H_s   ``r_d, h_star, H_s``  m       standoff radius, height above target, scale
Γ_i            ``gammas[j, i]``      –       surface function of obstacle i at P̃_j
Γ_safe,i       ``gamma_safe[i]``     –       Γ of the shell AVOID_SHELL_M outside the surrogate
K_c            COLLISION_PENALTY     –       φ(Γ < 1)
x              ``X[k]``              –       decision vector (ρ0, σ0, θ) per optimised obstacle
=============  ====================  ======  ==============================================

Design choices (the method leaves them open; numbers measured with the commands in the
report and docs):

* **Which obstacles are optimised.**  The default-coefficient rollout records each active
  obstacle's *influence*, max_j ω̃_i ‖ū_i − u‖ / V0 (how much it bends the flow along the
  path).  Obstacles below ``INFLUENCE_EPS`` cannot change the path, so their coefficients are
  not decision variables; of the rest the ``max_active_obstacles`` with the largest influence
  are.  If none is influential, nothing is optimised (the defaults are returned, no PSO).
* **Γ_safe per obstacle.**  One Γ_safe for all shapes means very different distances (Γ = 1.3
  is 18 m off a 130 m dome but 4 m off a box face with exponent 4), so Γ_safe,i is the Γ of the
  surrogate scaled out by AVOID_SHELL_M along its smallest horizontal semi-axis:
  (1 + δ/min(a, b))^(2 min(p, q)).
* **Keeping the previous choice** (hysteresis).  PSO on a fresh random swarm each cycle can
  hop between equally good optima (left vs right of an obstacle) and make the flight chatter.
  Last cycle's optimum is a particle; it is kept unless the new best is lower by
  HYSTERESIS_SHARE of the improvement over the defaults + HYSTERESIS_ABS, and only while it is
  not worse than the default.
* **Never worse than the defaults on the rollout cost**: the default set is always a particle.
* **Real-time budget.**  The nominal 16 × 12 × 30 × K rollouts would cost tens of ms.  Three
  cuts keep the cycle short (numbers: ``flowtrack bench``, docs/method.md §6.6): (i) a full
  PSO only every ``reoptimize_period_s`` (the planner key ``optimizer_period_s``) or when
  the active set changes; between, the held choice and the defaults are re-scored (2 rollouts) and the
  held one is kept only while not worse, re-scored carrying only the obstacles that bent the
  default/warm rollout by ≥ RELEVANCE_EPS (the search itself carries every active obstacle); (iii) the PSO iterations are capped by
  ``optimizer_work_budget`` work units (deterministic, never wall-clock) and stop early once
  J_avoid = 0 and the best cost stalls; screen, swarm and refinement together spend at most
  REFINE_BUDGET_FACTOR budgets (plus one refinement iteration).  The whole PSO is one kernel call (flowtrack.planner.optimize.pso_kernel);
  ``prange`` over the particles measured slower on 2 cores than the serial loop.
* **Determinism**: the PSO's Generator is ``default_rng([seed, round(time_s·1000)])``: the same
  inputs at the same time give the same choice, with no global RNG state.  (One Generator is
  reseeded into that state, flowtrack.planner.optimize.seeding: the same numbers for less time.)
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field

import numpy as np

from flowtrack.planner.optimize.horizon import AVOID_SHELL_M, encounter_horizon
from flowtrack.planner.guidance.lgvf import orbit_sign_of
from flowtrack.planner.optimize.seeding import ReseededGenerator
from flowtrack.planner.optimize.pso import (  # noqa: F401  (re-exported: the optimiser's constants in one place)
    EARLY_STOP_PATIENCE, EARLY_STOP_TOL, PSO_C1, PSO_C2, PSO_INERTIA, PSO_VMAX_FRACTION, PsoResult, latin_hypercube,
    pso_minimize,
)
from flowtrack.planner.avoidance.obstacles import obstacle_set
from flowtrack.planner.optimize.packed import PackedObstacles
from flowtrack.planner.optimize.pso_kernel import pso_start
from flowtrack.planner.optimize.rollout import (
    ALTITUDE_MARGIN_M,
    COLLISION_PENALTY,
    STALL_SPEED_FRACTION,
    altitude_cost,
    avoidance_cost,
    smoothness_cost,
    tracking_cost,
    vehicle_step,
)
from flowtrack.planner.config import PlannerConfig
from flowtrack.planner.estimation.prediction import _target_rows, target_path
from flowtrack.planner.types import CostWeights, HorizonMode, LgvfParams, StepLimits, UavLimits, UavState

__all__ = [
    "COLLISION_PENALTY", "AVOID_SHELL_M", "RHO0_BOUNDS", "SIGMA0_BOUNDS", "THETA_BOUNDS",
    "OptimizerChoice", "PsoResult", "RecedingHorizonOptimizer", "altitude_cost", "avoidance_cost",
    "encounter_horizon", "gamma_safe_of", "pso_minimize", "smoothness_cost", "tracking_cost",
]

RHO0_BOUNDS = (0.1, 3.0)
SIGMA0_BOUNDS = (0.05, 3.0)
THETA_BOUNDS = (-math.pi, math.pi)

INFLUENCE_EPS = PlannerConfig.key_default("optimizer_influence_min")  # the planner key's default
"""An obstacle bending the default rollout's flow by less than 2 % of V0 is not optimised."""

HYSTERESIS_SHARE = PlannerConfig.key_default("optimizer_hysteresis_share")  # the planner key's default
"""Last cycle's optimum is kept unless the new best improves on it by more than this share of
the whole improvement over the defaults (J_warm − J_best > 0.05 (J_default − J_best) + abs):
a relative-to-J rule kept the warm start (often the defaults themselves) where the search had
found most of the possible gain, which is a few per cent of J."""
HYSTERESIS_ABS = 1e-5

DEFAULT_SEED = 20150937

RELEVANCE_EPS = PlannerConfig.key_default("optimizer_relevance_min")  # the planner key's default
"""Obstacles bending the default/warm rollouts by less than 0.5 % of V0 are left out of the
re-scoring of a held choice between full optimisations (the search carries them all)."""

WORK_BUDGET = PlannerConfig.key_default("optimizer_work_budget")
"""Default of the planner key ``optimizer_work_budget``: work units per optimisation, one unit = one rollout step of one obstacle or of the UAV
itself (LGVF, limits, costs): bounds the PSO iterations so the slowest cycle stays inside the
15 ms budget (measured ≈ 1–1.5 µs per unit on the 2-core machine)."""

MIN_PSO_ITERATIONS = PlannerConfig.key_default("pso_min_iterations")  # the planner key's default

SCREEN_SAMPLES = PlannerConfig.key_default("optimizer_screen_samples")  # the planner key's default
SCREEN_SEEDS = PlannerConfig.key_default("optimizer_screen_seeds")  # the planner key's default
"""The swarm's particles seeded from the best of the screen (besides the warm start and the
defaults): with 4, circle-cutter's search kept one basin too often (``flowtrack optgap``)."""
EDGE_SIGMA_FRACTIONS = (1 / 6, 2 / 6, 3 / 6, 4 / 6, 5 / 6)
"""Screen points on the ρ0 = max edge: σ0 at these fractions of its range (:func:`_fixed_points`) ..."""
EDGE_RHO_FRACTIONS = (1 / 6, 2 / 6, 3 / 6)
"""... on the σ0 = max edge: ρ0 at these fractions of its range ..."""
VALLEY_SIGMAS = (0.2, 0.4)
VALLEY_RHO_FRACTIONS = (1 / 6, 2 / 6, 3 / 6, 4 / 6)
"""... and, with θ = 0 only, σ0 at VALLEY_SIGMAS and ρ0 at these fractions of its range: the
narrow valley of small tangential gain beside a tower on the loiter circle."""
FIXED_POINTS_PER_OBSTACLE = (2 * (4 + len(EDGE_SIGMA_FRACTIONS) + len(EDGE_RHO_FRACTIONS))
                             + len(VALLEY_SIGMAS) * len(VALLEY_RHO_FRACTIONS))
"""32: the screen's fixed points of one optimised obstacle (:func:`_fixed_points`)."""
FIXED_POINTS_FIT = PlannerConfig.key_default("optimizer_fixed_points_fit")  # the planner key's default
"""The screen's fixed points beyond the corners are scored while the least a full optimisation
then flies stays within this many of its budgets (:meth:`RecedingHorizonOptimizer._fixed_points_fit`)."""
REFINE_STEP = PlannerConfig.key_default("optimizer_refine_step")  # the planner key's default
"""First step of the compass search after the swarm, as a fraction of each variable's range."""
REFINE_STARTS = 3
REFINE_BUDGET_FACTOR = PlannerConfig.key_default("optimizer_budget_factor")  # the planner key's default
"""A full optimisation (swarm and refinement) spends at most this many times the swarm's work
budget, plus one refinement iteration of the swarm's best."""



def gamma_safe_of(axes: np.ndarray, exps: np.ndarray, shell_m: float = AVOID_SHELL_M) -> np.ndarray:
    """Γ_safe,i = (1 + δ/min(a_i, b_i))^(2 min(p_i, q_i)), (K,): Γ of the shell δ outside."""
    axes = np.asarray(axes, float).reshape(-1, 3)
    exps = np.asarray(exps, float).reshape(-1, 3)
    a = np.minimum(axes[:, 0], axes[:, 1])
    e = 2.0 * np.minimum(exps[:, 0], exps[:, 1])
    return (1.0 + shell_m / np.maximum(a, 1e-9)) ** e


# --------------------------------------------------------------------------------------
# The optimiser
# --------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True, eq=False)
class OptimizerChoice:
    """One cycle's choice.

    ``coefficients`` (K, 3) (ρ0, σ0, θ) for every obstacle (defaults where not optimised);
    ``planned_path_m`` (N+1, 3) ENU m, the chosen rollout (row 0 = the UAV now);
    ``horizon_steps`` N_k; ``optimised`` (K,) bool, whose coefficients were decision variables;
    ``cost`` / ``default_cost`` the rollout cost of the choice and of the defaults;
    ``evaluations`` rollouts run this cycle; ``iterations`` PSO iterations (0 = no PSO).
    """

    coefficients: np.ndarray
    planned_path_m: np.ndarray
    horizon_steps: int
    optimised: np.ndarray
    cost: float
    default_cost: float
    evaluations: int
    iterations: int


class RecedingHorizonOptimizer:
    """Chooses (ρ0, σ0, θ) per obstacle each planning cycle (docs/method.md §6).

    Parameters
    ----------
    config : planner settings (horizon, PSO budget, weights, LGVF parameters).
    limits : the UAV's flight envelope (V0, turn rate, climb/dive, altitude band).
    seed : base seed of the per-cycle Generator.
    kernel : "batched" (flowtrack.planner.optimize.rollout.evaluate_batch, all particles side by
        side), the one kernel backend the product ships.
    work_budget : work units per full optimisation (default: the planner key
        ``optimizer_work_budget``, see WORK_BUDGET).
    """

    def __init__(self, config: PlannerConfig, limits: UavLimits, *, seed: int = DEFAULT_SEED,
                 reoptimize_period_s: float | None = None, work_budget: int | None = None,
                 kernel: str = "batched"):
        self.config = config
        self.limits = limits
        self.seed = int(seed)
        self.V0 = float(limits.speed_mps)
        self.dt = float(config.optimiser.horizon_step_s)
        self.dpsi_max = limits.max_turn_rate_rad_s * self.dt
        self.gam_climb = float(limits.max_climb_rad)
        self.gam_dive = float(limits.max_dive_rad)
        self.dgamma_max = self.gam_climb + self.gam_dive
        self.tan_gc = math.tan(min(limits.max_climb_rad, limits.max_dive_rad))
        self.orbit_sign = orbit_sign_of(config.tracking.orbit)
        self.step_limits = StepLimits(self.V0, self.dt, float(self.dpsi_max), self.gam_climb,
                                      self.gam_dive, float(limits.min_altitude_m),
                                      float(limits.max_altitude_m))
        self.lgvf = LgvfParams(float(config.tracking.standoff_radius_m), float(config.tracking.standoff_height_m),
                               float(config.tracking.height_scale_m), self.tan_gc, self.orbit_sign,
                               config.tracking.lgvf_mode.code)
        self.weights = CostWeights(float(config.optimiser.weight_track), float(config.optimiser.weight_avoid),
                                   float(config.optimiser.weight_altitude), float(config.optimiser.weight_smooth),
                                   self.dgamma_max)
        self.n_particles = max(int(config.optimiser.pso_particles), 2)
        self._last = None  # (K, 3) last chosen coefficients, per obstacle index
        self._held: _Held | None = None
        self._static_key = None
        self._static: PackedObstacles | None = None
        self.reoptimize_period_s = float(reoptimize_period_s if reoptimize_period_s is not None
                                         else config.optimiser.period_s)
        self.work_budget = int(config.optimiser.work_budget if work_budget is None else work_budget)
        if kernel == "batched":
            from flowtrack.planner.optimize.pso_kernel import BatchedKernel

            self._kernel = BatchedKernel(self)
        else:
            raise ValueError(f"RecedingHorizonOptimizer: kernel must be 'batched', not {kernel!r}")
        # Whether choose() decides a turn-guard problem beside its last rollout (the batched
        # kernel with two or more threads); may be set False (flowtrack bench compares).
        self.guard_beside = bool(getattr(self._kernel, "runs_beside", False))
        self._rng = ReseededGenerator()
        self.stats = KernelStats()
        self._warm_up()
        self.stats = KernelStats()
        # flowtrack optgap: a list here receives one flowtrack.planner.optimize.optgap.OptProblem per
        # full optimisation (None: nothing recorded, nothing spent).
        self.problem_log: list | None = None

    @property
    def kernel_threads(self) -> int:
        """Threads each batch of rollouts is split over (flowtrack.planner.optimize.packed.kernel_threads;
        1 on the reference kernel).  The costs, and so every choice, do not depend on it."""
        return int(getattr(self._kernel, "chunks", 1))

    def _run(self, X, opt_idx, base, state, n_steps, tpos, tvel, sub: PackedObstacles):
        """Evaluate candidates X (P', D) with P' ≤ the kernel's ``max_batch``; returns (costs,
        avoid) views.
        The chosen kernel keeps particle 0's path and influence (``_kernel.path0``/``infl0``).
        ``state`` (5,) = (x, y, z, course, climb) of the UAV now."""
        t0 = time.perf_counter()
        out = self._kernel.run(X, opt_idx, base, state, n_steps, tpos, tvel, sub)
        st = self.stats
        st.kernel_s += time.perf_counter() - t0
        st.obstacle_evals += X.shape[0] * n_steps * sub.size
        return out

    def _run_beside(self, X, opt_idx, base, state, n_steps, tpos, tvel, sub: PackedObstacles,
                    job, coeffs):
        """:meth:`_run` with the turn guard's ``job`` decided for ``coeffs`` on another thread
        (flowtrack.planner.optimize.pso_kernel.BatchedKernel.run_beside).  Timed into ``beside_s``, not
        ``kernel_s``: the call lasts as long as the longer of the two."""
        t0 = time.perf_counter()
        out = self._kernel.run_beside(X, opt_idx, base, state, n_steps, tpos, tvel, sub, job,
                                      coeffs)
        st = self.stats
        st.beside_s += time.perf_counter() - t0
        st.beside_calls += 1
        return out

    def _minimize(self, lower, upper, periodic, n_iterations, rng, seeds, opt_idx, base, state,
                  n_steps, tpos, tvel, sub: PackedObstacles) -> PsoResult:
        """The PSO over the rollout cost (flowtrack.planner.optimize.pso.pso_minimize; on the batched
        kernel the whole swarm runs in one call, flowtrack.planner.optimize.pso_kernel)."""
        if not self._kernel.one_call_pso:  # the reference times each batch itself (_run)
            return self._kernel.minimize(lower, upper, periodic, n_iterations, rng, seeds,
                                         opt_idx, base, state, n_steps, tpos, tvel, sub)
        t0 = time.perf_counter()
        res = self._kernel.minimize(lower, upper, periodic, n_iterations, rng, seeds, opt_idx,
                                    base, state, n_steps, tpos, tvel, sub)
        st = self.stats
        st.kernel_s += time.perf_counter() - t0
        st.obstacle_evals += res.evaluations * n_steps * sub.size
        return res

    @staticmethod
    def _warm_up_obstacle() -> PackedObstacles:
        """One tower: the obstacle of the warm-up problems."""
        axes = np.array([[40.0, 40.0, 150.0]])
        return PackedObstacles.of(obstacle_set(np.array([[200.0, 0.0, 0.0]]), axes, np.ones((1, 3)),
                                               np.zeros(1), np.zeros((1, 3)),
                                               gamma_safe_of(axes, np.ones((1, 3)))))

    def _warm_up(self) -> None:
        """Compile (or load from numba's cache) every kernel so no cycle pays for it."""
        sub = self._warm_up_obstacle()
        n = 3
        tpos = np.zeros((n + 1, 3))
        tvel = np.zeros((n + 1, 3))
        base = np.array([[1.0, 1.0, 0.0]])
        X = np.tile(base.ravel(), (2, 1))
        state = np.array([0.0, -150.0, 100.0, 0.0, 0.0])
        one = np.array([0], np.int64)
        self._run(X, one, base, state, n, tpos, tvel, sub)
        self._run(X[:, :0], np.zeros(0, np.int64), base, state, n, tpos, tvel, sub)
        lower = np.array([RHO0_BOUNDS[0], SIGMA0_BOUNDS[0], THETA_BOUNDS[0]])
        upper = np.array([RHO0_BOUNDS[1], SIGMA0_BOUNDS[1], THETA_BOUNDS[1]])
        self._minimize(lower, upper, np.array([False, False, True]), 2, np.random.default_rng(0),
                       X[:1], one, base, state, n, tpos, tvel, sub)
        if self._kernel.one_call_search:
            self._search(X, lower, upper, np.array([False, False, True]), 2,
                         np.random.default_rng(0), 1000, 4, one, base, state, n, tpos, tvel, sub)
        # The per-cycle helpers too (target rows, horizon rule, the generator's reseeding): the
        # first active cycle may come long after the start.
        self._rng.seeded((self.seed, 0))
        _target_rows(0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.1, self.dt, tpos, tvel)
        encounter_horizon(np.zeros((n + 1, 3)), sub.centers, sub.vel, sub.axes, self.dt, self.V0,
                          1, 2, 1.0)

    def warm_up_beside(self, job) -> None:
        """Compile (or load) the kernel that runs the turn guard's ``job`` beside a rollout
        (:meth:`choose`'s ``beside``), so no cycle pays for it; nothing without two kernel
        threads or a job."""
        if job is None or not self.guard_beside:
            return
        sub = self._warm_up_obstacle()
        n = 3
        rows = np.zeros((n + 1, 3))
        base = np.array([[1.0, 1.0, 0.0]])
        K = job.head[4].shape[1]
        coeffs = np.tile(base, (K, 1))
        state = np.array([0.0, -150.0, 100.0, 0.0, 0.0])
        self._run_beside(np.tile(base.ravel(), (2, 1)), np.array([0], np.int64), base, state, n,
                         rows, rows, sub, job, coeffs)
        self._run_beside(np.zeros((1, 0)), np.zeros(0, np.int64), base, state, n, rows, rows, sub,
                         job, coeffs)
        self.stats = KernelStats()

    def _obstacles(self, situation, idx: np.ndarray) -> PackedObstacles:
        """The active obstacles ``idx`` at their current centres and velocities; the static
        parts (axes, exponents, yaw and what follows from them) are built once per pack."""
        if self._static_key is not situation.axes:
            gs = gamma_safe_of(situation.axes, situation.exps, self.config.optimiser.avoid_shell_m)
            self._static = PackedObstacles.of(obstacle_set(
                situation.centers, situation.axes, situation.exps, situation.yaw,
                situation.velocities, gs))
            self._static_key = situation.axes
        sub = self._static.subset(idx)
        sub.vecs[0] = situation.centers[idx]
        sub.vecs[3] = situation.velocities[idx]
        return sub

    # -- one cycle -----------------------------------------------------------------------
    def choose(self, time_s: float, uav: UavState, target_tracker, situation, active: np.ndarray,
               coeffs: np.ndarray, beside=None) -> OptimizerChoice:
        """Coefficients for this cycle: :meth:`_choose`, timed into ``stats`` (``choose_s``,
        and ``full_s`` when it ran a full optimisation; flowtrack bench).

        ``beside``: this cycle's turn-guard problem (flowtrack.planner.avoidance.guard.GuardJob), or
        None.  With two or more kernel threads the cycle's last rollout, the one that confirms
        the coefficients (the held choice's re-score, or the chosen candidate's rollout), is
        run with the guard deciding for those coefficients on another thread; the planner
        takes that decision when the coefficients stand (TurnGuard.decide)."""
        n_full = len(self.stats.full)
        t0 = time.perf_counter()
        out = self._choose(time_s, uav, target_tracker, situation, active, coeffs,
                           beside if self.guard_beside else None)
        dt = time.perf_counter() - t0
        st = self.stats
        st.choose_s += dt
        if len(st.full) > n_full:
            st.full_s += dt
        return out

    def _choose(self, time_s: float, uav: UavState, target_tracker, situation, active: np.ndarray,
                coeffs: np.ndarray, beside=None) -> OptimizerChoice:
        """Coefficients for this cycle (see the module docstring).

        Parameters
        ----------
        time_s : s.  uav : the UAV's state.  target_tracker : flowtrack.planner.estimation.tracker.TargetTracker.
        situation : flowtrack.planner.avoidance.surrogate.ObstaclePack (K obstacles at their current estimates).
        active : (K,) bool.  coeffs : (K, 3) default (ρ0, σ0, θ).
        """
        c = self.config
        active = np.asarray(active, bool)
        coeffs = np.asarray(coeffs, float)
        K = active.shape[0]
        out = coeffs.copy()
        if self._last is None or self._last.shape != coeffs.shape:
            self._last = coeffs.copy()
            self._held = None
        idx = np.nonzero(active)[0]  # np.flatnonzero of the 1-D mask, without its Python layers
        if idx.size == 0:
            self._held = None
            return OptimizerChoice(out, np.zeros((0, 3)), 0, np.zeros(K, bool), 0.0, 0.0, 0, 0)
        p0 = np.asarray(uav.position_m, float)
        n_max = int(c.optimiser.horizon_max_steps)
        tpos_max, tvel_max = target_path(target_tracker.estimate_at(time_s), n_max, self.dt)
        state = np.array([p0[0], p0[1], p0[2], uav.course_rad, uav.climb_rad], float)
        base_def = np.ascontiguousarray(coeffs[idx])

        held = self._held
        if (held is not None and time_s - held.time_s < self.reoptimize_period_s - 1e-9
                and active.tobytes() == held.active_key):
            n_steps = held.n_steps
            tpos, tvel = tpos_max[: n_steps + 1], tvel_max[: n_steps + 1]
            # Re-plan only every reoptimize_period_s: between, the held choice is re-scored
            # against the defaults on the current situation and kept while not worse.
            opt_local = held.opt_local
            if base_def.tobytes() == held.base_key:
                X, base_keep = held.X, held.base_keep
            else:
                X = np.stack([held.coefficients[idx][opt_local].ravel(), base_def[opt_local].ravel()])
                base_keep = np.ascontiguousarray(base_def[held.keep])
            # The kept obstacles: built at the full optimisation, their centres and velocities
            # refreshed from the situation (the same rows as the subset of all active ones).
            sub_keep = held.sub_keep
            if self._static_key is situation.axes:
                sub_keep.vecs[0] = situation.centers[held.keep_idx]
                sub_keep.vecs[3] = situation.velocities[held.keep_idx]
            else:
                sub_keep = self._obstacles(situation, held.keep_idx)
            if beside is None:
                costs, _ = self._run(X, held.r_opt, base_keep, state, n_steps, tpos, tvel,
                                     sub_keep)
            else:
                kept = out.copy()
                kept[idx] = held.coefficients[idx]
                costs, _ = self._run_beside(X, held.r_opt, base_keep, state, n_steps, tpos, tvel,
                                            sub_keep, beside, kept)
            held_cost, default_cost = float(costs[0]), float(costs[1])
            if held_cost <= default_cost + HYSTERESIS_ABS:
                path = self._kernel.path0(n_steps)
                if beside is None:
                    out[idx] = held.coefficients[idx]
                else:
                    out = kept  # the same table, and the one the guard was decided for
                optimised = np.zeros(K, bool)
                optimised[idx[opt_local]] = True
                return OptimizerChoice(out, path, n_steps, optimised, held_cost, default_cost, 2, 0)

        sub = self._obstacles(situation, idx)
        none = np.zeros(0, np.int64)
        n_steps, default_cost = self._horizon(state, tpos_max, tvel_max, sub, base_def)
        tpos, tvel = tpos_max[: n_steps + 1], tvel_max[: n_steps + 1]
        base_warm = np.ascontiguousarray(self._last[idx])
        # Default and warm candidates with every active obstacle; they measure influence.  The
        # horizon rule's rollout is the default one when N_k = N_max: it is not flown twice.
        if default_cost is None:
            costs, _ = self._run(np.zeros((1, 0)), none, base_def, state, n_steps, tpos, tvel, sub)
            default_cost = float(costs[0])
        influence = self._kernel.infl0()
        default_path = self._kernel.path0(n_steps)
        evaluations = 1
        if not np.array_equal(base_warm, base_def):
            self._run(np.zeros((1, 0)), none, base_warm, state, n_steps, tpos, tvel, sub)
            evaluations += 1
            influence = np.maximum(influence, self._kernel.infl0())
        order = np.argsort(-influence, kind="stable")
        opt_local = np.sort(order[influence[order] >= c.optimiser.influence_min][: c.optimiser.max_active_obstacles])
        if opt_local.size == 0:
            self._last[idx] = coeffs[idx]
            self._held = None
            return OptimizerChoice(out, default_path, n_steps, np.zeros(K, bool), default_cost,
                                   default_cost, evaluations, 0)

        # The search carries every active obstacle: a candidate that swings wide meets obstacles
        # the default and warm rollouts never came near (a reduced set chose paths into them on
        # demo, ``flowtrack optgap``).  The held choice is re-scored on the relevant ones only.
        relevant = influence >= c.optimiser.relevance_min
        relevant[opt_local] = True
        keep = np.flatnonzero(relevant)
        opt_idx = opt_local.astype(np.int64)
        lower, upper, periodic = _bounds(opt_local.size)
        x_warm = base_warm[opt_local].ravel()
        x_def = base_def[opt_local].ravel()
        per_iteration = self.n_particles * max(n_steps, 1) * (sub.size + 1)
        iterations = int(min(c.optimiser.pso_iterations, max(c.optimiser.pso_min_iterations, self.work_budget // per_iteration)))
        rng = self._rng.seeded((self.seed, int(round(time_s * 1000.0))))  # default_rng's state
        per_rollout = max(n_steps, 1) * (sub.size + 1)
        budget_rollouts = self.work_budget * c.optimiser.budget_factor // per_rollout
        seeds0 = np.stack([x_warm, x_def])
        if self._kernel.one_call_search and c.optimiser.screen_samples > 0:
            (x, best_cost, n_screen, n_swarm, swarm_iterations, n_refine, warm_cost,
             def_cost_pso) = self._search(seeds0, lower, upper, periodic, iterations, rng,
                                          budget_rollouts, per_rollout, opt_idx, base_def,
                                          state, n_steps, tpos, tvel, sub)
            evaluations += n_screen + n_swarm + n_refine
        else:
            seeds, n_screen = self._screen(np.stack([x_warm, x_def]), lower, upper, rng,
                                           budget_rollouts, opt_idx, base_def, state, n_steps, tpos,
                                           tvel, sub)
            evaluations += n_screen
            res = self._minimize(lower, upper, periodic, iterations, rng, seeds, opt_idx, base_def,
                                 state, n_steps, tpos, tvel, sub)
            evaluations += res.evaluations
            warm_cost, def_cost_pso = float(res.seed_costs[0]), float(res.seed_costs[1])
            X0, f0 = _refine_starts(res)
            # The refinement's starts and then its iterations are cut to what is left of the budget
            # (at least one iteration from the swarm's best, so a large problem still gets a step).
            left = max(self.work_budget * c.optimiser.budget_factor - (res.evaluations + n_screen) * per_rollout, 0)
            per_start = _compass_directions(X0.shape[1]).shape[0] * per_rollout
            n_starts = int(min(X0.shape[0], max(1, left // per_start)))
            refine_iterations = int(min(c.optimiser.refine_iterations, max(1, left // (n_starts * per_start))))
            x, best_cost, n_refine = self._refine(X0[:n_starts], f0[:n_starts], lower, upper, periodic,
                                                  refine_iterations, opt_idx, base_def, state, n_steps,
                                                  tpos, tvel, sub)
            evaluations += n_refine
            swarm_iterations = res.iterations
        # Hysteresis: keep last cycle's optimum unless clearly beaten (and not worse than default).
        if (warm_cost <= def_cost_pso
                and warm_cost - best_cost <= c.optimiser.hysteresis_share * (def_cost_pso - best_cost) + HYSTERESIS_ABS):
            x, best_cost = x_warm, warm_cost
        chosen = _with(base_def, opt_local, x)
        # The chosen rollout with every active obstacle (diagnostics, and the final guard).
        if beside is None:
            costs, _ = self._run(np.zeros((1, 0)), none, chosen, state, n_steps, tpos, tvel, sub)
        else:
            final = out.copy()
            final[idx] = chosen
            costs, _ = self._run_beside(np.zeros((1, 0)), none, chosen, state, n_steps, tpos,
                                        tvel, sub, beside, final)
        evaluations += 1
        out[idx] = chosen
        self._last[idx] = chosen
        if float(costs[0]) > default_cost:
            # Never worse than the defaults (a guard: the search scores on this same set).
            out[idx] = base_def
            self._last[idx] = base_def
            self._held = None
            self.stats.full.append((evaluations, swarm_iterations))
            if self.problem_log is not None:  # flowtrack optgap (flowtrack.planner.optimize.optgap.capture)
                self._log_problem(time_s, state, tpos, tvel, sub, n_steps, idx, opt_local, base_def,
                                  lower, upper, periodic, out[idx], default_cost, default_cost,
                                  evaluations, swarm_iterations, chosen, float(costs[0]))
            return OptimizerChoice(out, default_path, n_steps, np.zeros(K, bool), default_cost,
                                   default_cost, evaluations, swarm_iterations)
        path = self._kernel.path0(n_steps)
        optimised = np.zeros(K, bool)
        optimised[idx[opt_local]] = True
        self._held = _Held(float(time_s), n_steps, active.tobytes(), out.copy(), opt_local, keep,
                           np.searchsorted(keep, opt_local).astype(np.int64),
                           base_def.tobytes(),
                           np.stack([out[idx][opt_local].ravel(), base_def[opt_local].ravel()]),
                           np.ascontiguousarray(base_def[keep]), idx[keep],
                           self._obstacles(situation, idx[keep]))
        self.stats.full.append((evaluations, swarm_iterations))
        if self.problem_log is not None:  # flowtrack optgap (flowtrack.planner.optimize.optgap.capture)
            self._log_problem(time_s, state, tpos, tvel, sub, n_steps, idx, opt_local, base_def,
                              lower, upper, periodic, out[idx], float(costs[0]), default_cost,
                              evaluations, swarm_iterations)
        return OptimizerChoice(out, path, n_steps, optimised, float(costs[0]), default_cost,
                               evaluations, swarm_iterations)

    def _log_problem(self, *args) -> None:
        """Append this full optimisation to ``problem_log`` (flowtrack.planner.optimize.optgap.capture)."""
        from flowtrack.planner.optimize.optgap import capture

        self.problem_log.append(capture(self, *args))

    def _search(self, seeds0, lower, upper, periodic, iterations, rng, budget_rollouts,
                per_rollout, opt_idx, base, state, n_steps, tpos, tvel, sub: PackedObstacles):
        """:meth:`_screen`, :meth:`_minimize`, :func:`_refine_starts` and :meth:`_refine` in one
        kernel call (flowtrack.planner.optimize.pso_kernel.search_packed): the screen's points and every
        random number are drawn here first, in the order those draw them, so both give the same
        choice bit for bit (tested).  Returns (x, cost, screened, swarm evaluations, swarm
        iterations, refinement rollouts, warm cost, default cost)."""
        M = seeds0.shape[1] // 3
        full = self._fixed_points_fit(M, budget_rollouts)
        X = np.concatenate([_fixed_points(seeds0[0], lower, upper, full),
                            latin_hypercube(rng, self.config.optimiser.screen_samples, lower, upper)])
        n_seed = 2 + min(self.config.optimiser.screen_seeds, X.shape[0])
        x, v, rand = pso_start(lower, upper, self.n_particles, iterations, rng,
                               np.zeros((n_seed, lower.size)))
        t0 = time.perf_counter()
        out = self._kernel.search(
            X, seeds0, self.config.optimiser.screen_seeds, x, v, rand, lower, upper, periodic, iterations,
            _compass_directions(lower.size), self.work_budget * self.config.optimiser.budget_factor, per_rollout,
            int(self.config.optimiser.refine_iterations), REFINE_STARTS, self.config.optimiser.refine_step, opt_idx,
            base, state, n_steps, tpos, tvel, sub)
        st = self.stats
        st.kernel_s += time.perf_counter() - t0
        st.obstacle_evals += (out[2] + out[3] + out[5]) * n_steps * sub.size
        return out

    def _screen(self, seeds, lower, upper, rng, budget_rollouts, opt_idx, base, state, n_steps,
                tpos, tvel, sub: PackedObstacles) -> tuple[np.ndarray, int]:
        """Seeds of the swarm: ``seeds`` (warm, defaults) and the SCREEN_SEEDS best of a
        Latin hypercube of SCREEN_SAMPLES points and the fixed points of every optimised
        obstacle (:func:`_fixed_points`; beyond the corners only when they fit in the
        ``budget_rollouts`` of a full optimisation, :meth:`_fixed_points_fit`).  A swarm
        of 16 starting points and a few iterations misses narrow basins (σ0 ≈ 0.25 beside a
        tower, ``flowtrack optgap``); a wider first look is cheap next to the iterations it
        would take."""
        if self.config.optimiser.screen_samples <= 0:
            return seeds, 0
        M = seeds.shape[1] // 3
        full = self._fixed_points_fit(M, budget_rollouts)
        X = np.concatenate([_fixed_points(seeds[0], lower, upper, full),
                            latin_hypercube(rng, self.config.optimiser.screen_samples, lower, upper)])
        n = X.shape[0]
        costs = np.empty(n)
        step = self._kernel.max_batch
        for a in range(0, n, step):
            b = min(a + step, n)
            costs[a:b] = self._run(X[a:b], opt_idx, base, state, n_steps, tpos, tvel, sub)[0]
        best = np.argsort(costs, kind="stable")[:self.config.optimiser.screen_seeds]
        return np.concatenate([seeds, X[best]]), n

    def _fixed_points_fit(self, M: int, budget_rollouts: int) -> bool:
        """Whether the screen may score every fixed point of its M optimised obstacles (else the
        corners only): only if the least a full optimisation then flies (the default and warm
        rollouts, the whole screen, the swarm's MIN_PSO_ITERATIONS and one refinement
        iteration from one start) stays within FIXED_POINTS_FIT of its budget of
        ``budget_rollouts``.  A lone tower affords them many times over; ten obstacles with
        three optimised do not, and the points would take those cycles, already the slowest,
        further past their budget (``flowtrack bench``: a worst cycle of 6.7–8.1 ms with them
        in every cycle; with this rule the slowest cycle, 3 of 10 obstacles optimised, takes
        about 4.4 ms, README speed table)."""
        least = (2 + self.config.optimiser.screen_samples + FIXED_POINTS_PER_OBSTACLE * M
                 + self.n_particles * (self.config.optimiser.pso_min_iterations + 1) + _compass_directions(3 * M).shape[0])
        return least <= self.config.optimiser.fixed_points_fit * budget_rollouts

    def _refine(self, X0, f0, lower, upper, periodic, iterations, opt_idx, base, state, n_steps,
                tpos, tvel, sub: PackedObstacles) -> tuple[np.ndarray, float, int]:
        """Compass search from each start X0 (S, D) with costs f0 (S,): each iteration scores
        x + s ⊙ u for every direction u of :func:`_compass_directions` and every start (in kernel calls of at most
        the kernel's ``max_batch`` candidates), moves a start to its best candidate if that is lower, else
        halves its steps; s starts at REFINE_STEP of each variable's range (θ wraps, the others
        are clipped).  Returns (best x, its cost, rollouts).  The swarm finds the basins; this
        takes them to the bottom, which the swarm's last iterations approach only slowly
        (``flowtrack optgap``)."""
        X = np.array(X0, float).reshape(-1, np.shape(X0)[-1])
        f = np.array(f0, float).reshape(-1)
        S, D = X.shape
        if iterations <= 0 or D == 0:
            k = int(np.argmin(f))
            return X[k], float(f[k]), 0
        steps = np.tile(self.config.optimiser.refine_step * (upper - lower), (S, 1))
        dirs = _compass_directions(D)
        M = dirs.shape[0]
        lo = np.where(periodic, -np.inf, lower)
        hi = np.where(periodic, np.inf, upper)
        cand = np.empty((S, M, D))
        costs = np.empty(S * M)
        flat = cand.reshape(S * M, D)
        evaluations = 0
        for _ in range(iterations):
            np.multiply(dirs[None, :, :], steps[:, None, :], out=cand)
            cand += X[:, None, :]
            flat[:, periodic] = (flat[:, periodic] + math.pi) % (2.0 * math.pi) - math.pi
            np.clip(flat, lo, hi, out=flat)
            step = self._kernel.max_batch
            for a in range(0, S * M, step):
                b = min(a + step, S * M)
                costs[a:b] = self._run(flat[a:b], opt_idx, base, state, n_steps, tpos, tvel, sub)[0]
            evaluations += S * M
            per = costs.reshape(S, M)
            k = np.argmin(per, axis=1)
            better = per[np.arange(S), k] < f
            X[better] = cand[np.flatnonzero(better), k[better]]
            f[better] = per[better, k[better]]
            steps[~better] *= 0.5
        k = int(np.argmin(f))
        return X[k].copy(), float(f[k]), evaluations

    def _horizon(self, state: np.ndarray, tpos: np.ndarray, tvel: np.ndarray,
                 sub: PackedObstacles, base_def: np.ndarray) -> tuple[int, float | None]:
        """(N_k, the default rollout's cost if it was flown over exactly N_k steps, else None).
        N_max in HorizonMode.FIXED; else the encounter rule
        (flowtrack.planner.optimize.horizon.encounter_horizon) on the default rollout over N_max."""
        c = self.config
        n_max = int(c.optimiser.horizon_max_steps)
        if c.optimiser.horizon_mode is HorizonMode.FIXED:
            return n_max, None
        costs, _ = self._run(np.zeros((1, 0)), np.zeros(0, np.int64), base_def, state, n_max, tpos,
                             tvel, sub)
        cost = float(costs[0])
        n = int(encounter_horizon(self._kernel.path0(n_max), sub.centers, sub.vel, sub.axes,
                                  self.dt, self.V0, int(c.optimiser.horizon_min_steps), n_max,
                                  float(c.optimiser.avoid_shell_m)))
        return n, (cost if n == n_max else None)


def _with(base: np.ndarray, opt_local: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``base`` (K, 3) with the rows ``opt_local`` set to x (3M,), θ wrapped to [−π, π)."""
    chosen = base.copy()
    chosen[opt_local] = np.asarray(x, float).reshape(-1, 3)
    chosen[:, 2] = (chosen[:, 2] + math.pi) % (2.0 * math.pi) - math.pi
    return np.ascontiguousarray(chosen)


def _fixed_points(x: np.ndarray, lower: np.ndarray, upper: np.ndarray, full: bool = True) -> np.ndarray:
    """(32 M, 3 M), or (8 M, 3 M) with ``full`` false (the corners only): x with one obstacle's
    (ρ0, σ0) at a time moved to the screen's fixed points: the 4 corners of their bounds,
    EDGE_SIGMA_FRACTIONS of σ0 on the ρ0 = max edge and EDGE_RHO_FRACTIONS of ρ0 on the
    σ0 = max edge, each with θ at 0 and −π; and, with θ = 0,
    the valley points VALLEY_SIGMAS × VALLEY_RHO_FRACTIONS.  Where the real-time search fell
    short, the offline optimum sat on a bound of ρ0 or σ0 in most cycles (circle-cutter: often
    ρ0 = max, θ near ±π; moving-threat: σ0 = max, ρ0 ≈ 0.5, θ near ±π) or in a narrow valley at
    σ0 ≈ 0.2–0.45, θ ≈ 0 (circle-cutter, ``flowtrack optgap``): places that a Latin hypercube
    of a few dozen points rarely comes near."""
    template, mask = _fixed_point_template(tuple(float(v) for v in lower),
                                           tuple(float(v) for v in upper), bool(full))
    return np.where(mask, template, np.asarray(x, float).reshape(1, -1))


@functools.cache
def _fixed_point_template(lower: tuple, upper: tuple, full: bool) -> tuple[np.ndarray, np.ndarray]:
    """(points, mask) of :func:`_fixed_points` for these bounds: the fixed values in their
    block of rows and columns (mask true), x everywhere else (shared: never written)."""
    M = len(lower) // 3
    blocks, masks = [], []
    for o in range(M):
        pts = _obstacle_points(lower[3 * o], upper[3 * o], lower[3 * o + 1], upper[3 * o + 1], full)
        block = np.zeros((pts.shape[0], 3 * M))
        block[:, 3 * o: 3 * o + 3] = pts
        m = np.zeros(block.shape, bool)
        m[:, 3 * o: 3 * o + 3] = True
        blocks.append(block)
        masks.append(m)
    template, mask = np.concatenate(blocks), np.concatenate(masks)
    template.setflags(write=False)
    mask.setflags(write=False)
    return template, mask


@functools.cache
def _obstacle_points(lo_r: float, hi_r: float, lo_s: float, hi_s: float, full: bool) -> np.ndarray:
    """(32, 3), or (8, 3) without ``full``: one obstacle's fixed (ρ0, σ0, θ) of
    :func:`_fixed_points` for these bounds (shared: never written)."""
    pairs = [(rho, sigma) for rho in (lo_r, hi_r) for sigma in (lo_s, hi_s)]
    if full:
        pairs += [(hi_r, lo_s + f * (hi_s - lo_s)) for f in EDGE_SIGMA_FRACTIONS]
        pairs += [(lo_r + f * (hi_r - lo_r), hi_s) for f in EDGE_RHO_FRACTIONS]
    points = [(rho, sigma, theta) for rho, sigma in pairs for theta in (0.0, -math.pi)]
    if full:
        points += [(lo_r + f * (hi_r - lo_r), sigma, 0.0) for sigma in VALLEY_SIGMAS
                   for f in VALLEY_RHO_FRACTIONS]
    out = np.array(points, float)
    out.setflags(write=False)
    return out


@functools.cache
def _compass_directions(D: int) -> np.ndarray:
    """(M, D) moves of the compass search in units of each variable's step: ±e_d for every
    variable, and per obstacle ±(e_ρ − e_σ), ±(e_ρ + e_σ).  ρ0 and σ0 trade off (more
    repulsion with less tangential flow bends the path alike), so the cost has curved valleys
    across the axes that moves along the axes alone descend only in tiny steps (a tower on the
    loiter circle, ``flowtrack optgap``)."""
    rows = [s * np.eye(D)[d] for d in range(D) for s in (1.0, -1.0)]
    for o in range(D // 3):
        for a, b in ((1.0, -1.0), (-1.0, 1.0), (1.0, 1.0), (-1.0, -1.0)):
            u = np.zeros(D)
            u[3 * o], u[3 * o + 1] = a, b
            rows.append(u)
    out = np.array(rows)
    out.setflags(write=False)
    return out


def _refine_starts(res: PsoResult) -> tuple[np.ndarray, np.ndarray]:
    """Starts of the refinement, at most REFINE_STARTS: the swarm's best; the warm start's
    personal best (particle 0: last cycle's optimum, moved by the swarm), which follows its
    basin from cycle to cycle; and the best particle whose coefficients turn the other way
    round some optimised obstacle (θ on the other side of ±π/2).  The cost often has one basin
    on each side, a few per cent apart, and a swarm of a few iterations picks the wrong one
    about as often as not (``flowtrack optgap``)."""
    x = np.asarray(res.x, float)
    X, f = [x], [float(res.cost)]
    if res.pbest is None:
        return np.stack(X), np.array(f)
    # |a − b| ≤ 1e-9 everywhere (np.allclose with rtol = 0 on these finite points, at a
    # tenth of its cost).
    if REFINE_STARTS >= 2 and not bool((np.abs(res.pbest[0] - x) <= 1e-9).all()):
        X.append(res.pbest[0])
        f.append(float(res.pcost[0]))
    side = np.abs(res.pbest[:, 2::3]) > 0.5 * math.pi
    other = np.any(side != (np.abs(x[2::3]) > 0.5 * math.pi), axis=1)
    other[0] = False
    if len(X) < REFINE_STARTS and other.any():
        k = np.flatnonzero(other)[int(np.argmin(res.pcost[other]))]
        X.append(res.pbest[k])
        f.append(float(res.pcost[k]))
    return np.stack(X), np.array(f)


@functools.cache
def _bounds(m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """PSO bounds and periodic flags of m optimised obstacles (shared: never written)."""
    return (np.tile([RHO0_BOUNDS[0], SIGMA0_BOUNDS[0], THETA_BOUNDS[0]], m),
            np.tile([RHO0_BOUNDS[1], SIGMA0_BOUNDS[1], THETA_BOUNDS[1]], m),
            np.tile([False, False, True], m))


@dataclass(frozen=True, slots=True, eq=False)
class _Held:
    """The last optimised choice: when, for which active set, and which were optimised."""

    time_s: float
    n_steps: int
    active_key: bytes
    coefficients: np.ndarray
    opt_local: np.ndarray
    keep: np.ndarray
    r_opt: np.ndarray
    base_key: bytes       # the defaults of the hold, and the two candidates re-scored on them
    X: np.ndarray
    base_keep: np.ndarray
    keep_idx: np.ndarray  # the kept obstacles' indices in the situation, and the kept set
    sub_keep: PackedObstacles  # (its centres and velocities rewritten every held cycle)


@dataclass(slots=True)
class KernelStats:
    """What the optimiser's kernel did since the last reset: seconds inside the batch kernel,
    obstacle evaluations made there (particles × steps × obstacles), and (evaluations,
    iterations) of every full optimisation (a cycle that ran the PSO)."""

    kernel_s: float = 0.0
    obstacle_evals: int = 0
    full: list = field(default_factory=list)
    choose_s: float = 0.0    # wall time inside choose(), every cycle
    full_s: float = 0.0      # ... of it, in the cycles that ran a full optimisation
    beside_s: float = 0.0    # seconds in calls that also decided the turn guard (not in kernel_s)
    beside_calls: int = 0    # those calls (their rollouts are not in obstacle_evals)
