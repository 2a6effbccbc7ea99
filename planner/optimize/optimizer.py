"""Varying receding-horizon optimisation of the IFDS reaction coefficients (docs/method.md §6, §7;
symbols and design choices: flowtrack.planner.optimize).

Once per planning cycle with at least one active obstacle the :class:`RecedingHorizonOptimizer`

1. keeps its last optimised choice while it holds (flowtrack.planner.optimize.hold): re-scored
   against the defaults, kept while not worse (after a loss, optionally the defaults until its period ends);
2. else sets the horizon N_k from the encounter along the default rollout
   (:func:`encounter_horizon`), the target predicted by its EKF and the obstacles as c + v t;
3. selects the obstacles to optimise: the ``max_active_obstacles`` whose influence on the
   default and warm rollouts (LGVF → IFDS → turn-rate, climb/dive and altitude limits of
   docs/method.md §5, constant speed V0) is at least INFLUENCE_EPS;
4. searches their (ρ0, σ0, θ), minimising the rollout cost (:func:`tracking_cost`,
   :func:`avoidance_cost`, :func:`altitude_cost`, :func:`smoothness_cost`, weighted by the
   config) within the cycle's work budget: a Latin-hypercube and fixed-point screen seeds a
   warm-started, deterministically seeded PSO whose best, warm and other-side particles a
   compass search refines, in one kernel call (flowtrack.planner.optimize.search; its
   convergence is measured by ``flowtrack optgap``);
5. keeps last cycle's optimum unless clearly beaten (hysteresis), and accepts the choice
   unless its rollout with every active obstacle is worse than the defaults'.

Each step is one method of the optimiser with named inputs and outputs
(flowtrack.planner.optimize.choice); the kernels are reached through a
flowtrack.planner.optimize.backend.RolloutBackend.
"""

from __future__ import annotations

import time

import numpy as np

from flowtrack.planner.config import PlannerConfig
from flowtrack.planner.estimation.prediction import target_path, target_rows
from flowtrack.planner.optimize.backend import Problem, RolloutBackend
from flowtrack.planner.optimize.choice import Cycle, OptimizerChoice, Selection
from flowtrack.planner.optimize.hold import Held, rebase
from flowtrack.planner.optimize.horizon import encounter_horizon
from flowtrack.planner.optimize.packed import rollout_params
from flowtrack.planner.optimize.records import Bounds
from flowtrack.planner.optimize.rules import (
    DEFAULT_SEED,
    HYSTERESIS_ABS,
    hysteresis_choice,
    optimised_and_relevant,
    search_box,
    with_rows,
)
from flowtrack.planner.optimize.search import SearchOutcome, search_budget, search_start
from flowtrack.planner.optimize.seeding import ReseededGenerator
from flowtrack.planner.optimize.situation import SituationObstacles
from flowtrack.planner.optimize.stats import KernelStats, TimedBackend
from flowtrack.planner.types import HorizonMode, UavLimits, UavState

_NONE = np.zeros(0, np.int64)  # no decision variable
_NO_X = np.zeros((1, 0))  # one candidate without decision variables: its base itself


class RecedingHorizonOptimizer:
    """Chooses (ρ0, σ0, θ) per obstacle each planning cycle (docs/method.md §6).

    Parameters
    ----------
    config : planner settings (horizon, PSO budget, weights, LGVF parameters).
    limits : the UAV's flight envelope (V0, turn rate, climb/dive, altitude band).
    seed : base seed of the per-cycle Generator.
    work_budget : work units per full optimisation (default: the planner key
        ``optimizer_work_budget``, see WORK_BUDGET).
    backend : the rollout kernels (flowtrack.planner.optimize.backend.RolloutBackend; default
        flowtrack.planner.optimize.batched.BatchedKernel, all particles side by side).
    """

    def __init__(
        self,
        config: PlannerConfig,
        limits: UavLimits,
        *,
        seed: int = DEFAULT_SEED,
        reoptimize_period_s: float | None = None,
        work_budget: int | None = None,
        backend: RolloutBackend | None = None,
    ):
        self.config = config
        self.limits = limits
        self.seed = int(seed)
        # The kernel records, derived once from the configuration (PlannerConfig.records).
        records = config.records(limits)
        self.step_limits, self.lgvf, self.weights = records.step, records.lgvf, records.weights
        self.V0, self.dt = self.step_limits.V0, self.step_limits.dt
        self.n_particles = max(int(config.optimiser.pso_particles), 2)
        self._n_max = int(config.optimiser.horizon_max_steps)
        self._last = np.zeros((0, 3))  # (K, 3) last chosen coefficients, per obstacle of the situation
        self.obstacle_ids: np.ndarray | None = None  # the situation's among the planner's obstacles (rebase)
        self._held: Held | None = None
        self._cooling: Held | None = None  # a hold that lost, while its period runs (defaults_after_loss)
        self._obstacles = SituationObstacles(config.optimiser.avoid_shell_m)
        period = config.optimiser.period_s if reoptimize_period_s is None else reoptimize_period_s
        self.reoptimize_period_s = float(period)
        self.work_budget = int(config.optimiser.work_budget if work_budget is None else work_budget)
        if backend is None:
            from flowtrack.planner.optimize.batched import BatchedKernel

            backend = BatchedKernel(
                rollout_params(self.step_limits, self.lgvf, self.weights),
                self.n_particles,
                int(config.optimiser.horizon_max_steps) + 1,
            )
        if not isinstance(backend, RolloutBackend):
            raise TypeError(f"RecedingHorizonOptimizer: backend {type(backend).__name__} is not a RolloutBackend")
        self._kernel = backend
        self._calls = TimedBackend(backend)
        # Whether choose() decides a turn-guard problem beside its last rollout (a backend with
        # two or more threads); may be set False (flowtrack bench compares).
        self.guard_beside = bool(backend.runs_beside)
        self._rng = ReseededGenerator()
        # flowtrack optgap: a list here receives one flowtrack.planner.optimize.optgap.OptProblem per
        # full optimisation (None: nothing recorded, nothing spent).
        self.problem_log: list | None = None

    @property
    def stats(self) -> KernelStats:
        """What the kernels did since the optimiser was built (flowtrack bench)."""
        return self._calls.stats

    @property
    def kernel_threads(self) -> int:
        """Threads each batch of rollouts is split over (flowtrack.planner.optimize.chunks.
        kernel_threads).  The costs, and so every choice, do not depend on it."""
        return int(self._kernel.threads)

    def warm_up(self) -> None:
        """Compile (or load from numba's cache) every kernel so no cycle pays for it, the
        per-cycle helpers too (target rows, horizon rule, the generator's reseeding): the
        first active cycle may come long after the start."""
        self._kernel.warm_up()
        self._rng.seeded((self.seed, 0))
        rows = np.zeros((4, 3))
        target_rows(0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.1, self.dt, rows, rows.copy())
        encounter_horizon(rows, rows[:1], rows[:1], rows[:1] + 1.0, self.dt, self.V0, 1, 2, 1.0)

    def warm_up_beside(self, job) -> None:
        """Compile (or load) the kernel that runs the turn guard's ``job`` beside a rollout
        (:meth:`choose`'s ``beside``), so no cycle pays for it; nothing without two kernel
        threads or a job."""
        if job is not None and self.guard_beside:
            self._kernel.warm_up_beside(job)

    def rebase(self, old_ids: np.ndarray, new_ids: np.ndarray, store: np.ndarray, default: np.ndarray) -> None:
        """What is kept per obstacle follows the situation's obstacles to ``new_ids`` (hold.rebase)."""
        self._last, self._held, self.obstacle_ids = rebase(self._last, self._held, old_ids, new_ids, store, default)
        self._cooling = None

    # -- one cycle -----------------------------------------------------------------------
    def choose(
        self,
        time_s: float,
        uav: UavState,
        target_tracker,
        situation,
        active: np.ndarray,
        coeffs: np.ndarray,
        beside=None,
    ) -> OptimizerChoice:
        """Coefficients for this cycle: :meth:`_choose`, timed into ``stats`` (``choose_s``,
        and ``full_s`` when it ran a full optimisation; flowtrack bench).

        ``beside``: this cycle's turn-guard problem (flowtrack.planner.avoidance.guard.GuardJob), or
        None.  With two or more kernel threads the cycle's last rollout, the one that confirms
        the coefficients (the held choice's re-score, or the chosen candidate's rollout), is
        run with the guard deciding for those coefficients on another thread; the planner
        takes that decision when the coefficients stand (TurnGuard.decide)."""
        n_full = len(self.stats.full)
        t0 = time.perf_counter()
        out = self._choose(
            time_s, uav, target_tracker, situation, active, coeffs, beside if self.guard_beside else None
        )
        dt = time.perf_counter() - t0
        st = self.stats
        st.choose_s += dt
        if len(st.full) > n_full:
            st.full_s += dt
        return out

    def _choose(
        self, time_s: float, uav: UavState, target_tracker, situation, active: np.ndarray, coeffs, beside=None
    ) -> OptimizerChoice:
        """Coefficients for this cycle (see the module docstring): the held choice while it
        holds, else a full optimisation: horizon and selection, search, hysteresis, acceptance;
        the defaults without a search while a lost hold's period runs (``defaults_after_loss``).

        ``target_tracker`` a flowtrack.planner.estimation.tracker.TargetTracker; ``situation`` the
        flowtrack.planner.avoidance.surrogate.ObstaclePack of K obstacles at their current estimates;
        ``active`` (K,) bool; ``coeffs`` (K, 3) the default (ρ0, σ0, θ)."""
        cyc = self._cycle(time_s, uav, target_tracker, active, coeffs, beside)
        if cyc is None:
            return OptimizerChoice(
                np.array(coeffs, float), np.zeros((0, 3)), 0, np.zeros(np.shape(active)[0], bool), 0.0, 0.0, 0, 0
            )
        held = self._held
        if held is not None and held.holds(time_s, self.reoptimize_period_s, cyc.active):
            choice = self._hold(cyc, held, situation)
            if choice is not None:
                return choice
            if self.config.optimiser.defaults_after_loss:  # the defaults until the hold's period ends
                self._cooling = held
        cooling = self._cooling is not None and self._cooling.holds(time_s, self.reoptimize_period_s, cyc.active)
        self._cooling = self._cooling if cooling else None
        sel = self._select(cyc, self._obstacles.subset(situation, cyc.idx))
        if sel.opt_local.size == 0 or cooling:  # nothing worth optimising (or cooling): the defaults
            if not cooling:  # (a cooling optimiser keeps its last choice as the next warm start)
                self._last[cyc.idx] = cyc.coeffs[cyc.idx]
            self._held = None
            return cyc.choice(
                sel.default_path, sel.prob.n_steps, None, sel.default_cost, sel.default_cost, sel.evaluations, 0
            )
        bounds = search_box(sel.opt_local.size)
        prob = sel.prob.with_base(cyc.base_def, sel.opt_local.astype(np.int64))
        x_warm = sel.base_warm[sel.opt_local].ravel()
        found = self._search(x_warm, cyc.base_def[sel.opt_local].ravel(), bounds, prob, time_s)
        x, _ = hysteresis_choice(found, x_warm, self.config.optimiser.hysteresis_share)
        return self._accept(
            cyc,
            situation,
            sel,
            prob,
            bounds,
            with_rows(cyc.base_def, sel.opt_local, x),
            sel.evaluations + found.evaluations,
            found.swarm_iterations,
        )

    def _cycle(self, time_s, uav, target_tracker, active, coeffs, beside) -> Cycle | None:
        """The cycle's inputs, or None without an active obstacle (then nothing is held)."""
        active = np.asarray(active, bool)
        coeffs = np.asarray(coeffs, float)
        if self._last.shape != coeffs.shape:  # the first cycle, or a new obstacle count
            self._last = coeffs.copy()
            self._held = None
        idx = np.nonzero(active)[0]  # np.flatnonzero of the 1-D mask, without its Python layers
        if idx.size == 0:
            self._held = None
            return None
        tpos_max, tvel_max = target_path(target_tracker.estimate_at(time_s), self._n_max, self.dt)
        p0 = uav.position_m
        state = np.array((p0[0], p0[1], p0[2], uav.course_rad, uav.climb_rad), float)
        return Cycle(time_s, active, idx, coeffs, np.ascontiguousarray(coeffs[idx]), state, tpos_max, tvel_max, beside)

    def _confirm(self, X, prob: Problem, beside, coeffs: np.ndarray):
        """The cycle's last rollout, the one that confirms the (K, 3) ``coeffs``: with the turn
        guard's job decided beside it for them when there is one."""
        if beside is None:
            return self._calls.run(X, prob)
        return self._calls.run_beside(X, prob, beside, coeffs)

    def _hold(self, cyc: Cycle, held: Held, situation) -> OptimizerChoice | None:
        """The held choice re-scored against the defaults on the current situation (the
        obstacles it kept, at their centres and velocities now); None if it is worse."""
        sub_keep = self._obstacles.refresh(held.sub_keep, situation, held.keep_idx)
        X, prob = held.rescore(cyc.idx, cyc.base_def, cyc.state, cyc.tpos_max, cyc.tvel_max, sub_keep)
        kept = cyc.coeffs.copy()
        kept[cyc.idx] = held.coefficients[cyc.idx]
        costs, _ = self._confirm(X, prob, cyc.beside, kept)
        held_cost, default_cost = float(costs[0]), float(costs[1])
        if held_cost > default_cost + HYSTERESIS_ABS:
            return None
        return cyc.choice(
            self._kernel.path0(prob.n_steps), prob.n_steps, kept, held_cost, default_cost, 2, 0, held.opt_local
        )

    def _horizon(self, prob_max: Problem) -> tuple[int, float | None]:
        """(N_k, the default rollout's cost if it was flown over exactly N_k steps, else None).
        N_max in HorizonMode.FIXED; else the encounter rule
        (flowtrack.planner.optimize.horizon.encounter_horizon) on the default rollout over N_max."""
        c = self.config.optimiser
        n_max = prob_max.n_steps
        if c.horizon_mode is HorizonMode.FIXED:
            return n_max, None
        costs, _ = self._calls.run(_NO_X, prob_max)
        cost = float(costs[0])
        sub = prob_max.sub
        n = int(
            encounter_horizon(
                self._kernel.path0(n_max),
                sub.centers,
                sub.vel,
                sub.axes,
                self.dt,
                self.V0,
                int(c.horizon_min_steps),
                n_max,
                float(c.horizon_reach_m),
            )
        )
        return n, (cost if n == n_max else None)

    def _select(self, cyc: Cycle, sub) -> Selection:
        """The horizon, and the default and warm rollouts with every active obstacle ``sub``:
        they measure each obstacle's influence, which decides what is optimised (the key
        ``optimizer_influence_min``, the ``max_active_obstacles`` most influential) and what a
        held choice re-scores (``optimizer_relevance_min``).  The horizon rule's rollout is the
        default one when N_k = N_max: it is not flown twice."""
        o = self.config.optimiser
        n_max = int(o.horizon_max_steps)
        n_steps, default_cost = self._horizon(
            Problem(_NONE, cyc.base_def, cyc.state, n_max, cyc.tpos_max, cyc.tvel_max, sub)
        )
        prob = Problem(
            _NONE, cyc.base_def, cyc.state, n_steps, cyc.tpos_max[: n_steps + 1], cyc.tvel_max[: n_steps + 1], sub
        )
        base_warm = np.ascontiguousarray(self._last[cyc.idx])
        if default_cost is None:
            costs, _ = self._calls.run(_NO_X, prob)
            default_cost = float(costs[0])
        influence = self._kernel.infl0()
        default_path = self._kernel.path0(n_steps)
        evaluations = 1
        if not np.array_equal(base_warm, cyc.base_def):
            self._calls.run(_NO_X, prob.with_base(base_warm, _NONE))
            evaluations += 1
            influence = np.maximum(influence, self._kernel.infl0())
        opt_local, relevant = optimised_and_relevant(influence, o)
        return Selection(prob, base_warm, default_cost, default_path, evaluations, opt_local, relevant)

    def _search(self, x_warm, x_def, bounds: Bounds, prob: Problem, time_s: float) -> SearchOutcome:
        """The screen, the swarm and the refinement of one full optimisation within its budget
        (flowtrack.planner.optimize.search): the screen's points and every random number drawn
        here, from the cycle's generator, then one backend call."""
        o = self.config.optimiser
        budget = search_budget(prob.n_steps, prob.sub.size, self.work_budget, self.n_particles, o)
        rng = self._rng.seeded((self.seed, int(round(time_s * 1000.0))))  # default_rng's state
        start = search_start(np.stack([x_warm, x_def]), bounds, budget, rng, self.n_particles, o)
        return self._calls.search(start, prob)

    def _accept(
        self,
        cyc: Cycle,
        situation,
        sel: Selection,
        prob: Problem,
        bounds: Bounds,
        chosen: np.ndarray,
        evaluations: int,
        iterations: int,
    ) -> OptimizerChoice:
        """The chosen (A, 3) coefficients' rollout with every active obstacle (diagnostics, and
        the final guard): kept, and held, unless worse than the defaults (a guard: the search
        scores on this same set)."""
        final = cyc.coeffs.copy()
        final[cyc.idx] = chosen
        costs, _ = self._confirm(_NO_X, prob.with_base(chosen, _NONE), cyc.beside, final)
        evaluations += 1
        cost = float(costs[0])
        self.stats.full.append((evaluations, iterations))
        idx = cyc.idx
        rejected = cost > sel.default_cost
        if self.problem_log is not None:  # flowtrack optgap (flowtrack.planner.optimize.optgap.capture)
            returned = (
                (cyc.base_def, sel.default_cost, sel.default_cost) if rejected else (chosen, cost, sel.default_cost)
            )
            searched = (chosen, cost) if rejected else ()
            self._log_problem(
                self.problem_log, cyc.time_s, prob, idx, bounds, *returned, evaluations, iterations, *searched
            )
        if rejected:
            self._last[idx] = cyc.base_def
            self._held = None
            return cyc.choice(
                sel.default_path, prob.n_steps, None, sel.default_cost, sel.default_cost, evaluations, iterations
            )
        self._last[idx] = chosen
        self._held = Held.of(
            cyc.time_s,
            prob.n_steps,
            cyc.active,
            final,
            idx,
            sel.opt_local,
            sel.keep,
            cyc.base_def,
            self._obstacles.subset(situation, idx[sel.keep]),
        )
        return cyc.choice(
            self._kernel.path0(prob.n_steps),
            prob.n_steps,
            final,
            cost,
            sel.default_cost,
            evaluations,
            iterations,
            sel.opt_local,
        )

    def _log_problem(self, log: list, *args) -> None:
        """Append this full optimisation to ``log``, the ``problem_log`` (flowtrack.planner.optimize.optgap)."""
        from flowtrack.planner.optimize.optgap import capture

        log.append(capture(self, *args))
