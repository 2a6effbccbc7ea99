"""The receding-horizon optimiser of the IFDS reaction coefficients (docs/method.md §6, §7).

Modules, by job: ``optimizer`` the optimiser and its cycle's steps (``choice`` the records
between them; ``hold`` the held choice; ``situation`` the obstacles as the kernels take them; ``rules`` its search box, thresholds
and hysteresis);
``search`` the Python side of a full optimisation's search (``screen`` its fixed points and
compass directions, ``pso`` the particle swarm); ``horizon`` the horizon rule; ``rollout``
the rollouts, ``cost`` their cost terms; the kernels: ``chunks`` (a batch over the threads), ``pso_kernel``
(the whole search in one call), ``beside`` (a rollout beside the turn guard), on the packed
arguments of ``packed`` and the records of ``records``; ``backend`` the protocol the optimiser
asks its kernels through, ``batched`` the planner's backend (``cores`` whether its batches
may use their threads now, the machine's load); ``stats`` the timers;
``seeding`` the per-cycle generator; ``optgap`` the measure of its convergence.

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
  REFINE_BUDGET_FACTOR budgets (plus one refinement iteration).  The whole search is one kernel call (flowtrack.planner.optimize.pso_kernel);
  ``prange`` over the particles measured slower on 2 cores than the serial loop.
* **Determinism**: the PSO's Generator is ``default_rng([seed, round(time_s·1000)])``: the same
  inputs at the same time give the same choice, with no global RNG state.  (One Generator is
  reseeded into that state, flowtrack.planner.optimize.seeding: the same numbers for less time.)
"""
