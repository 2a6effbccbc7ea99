"""Turn-feasibility guard: keep a turn-limited UAV out of the IFDS surrogates (docs/method.md §6.7).

The IFDS flow is impenetrable (no streamline enters Γ_i < 1), but a fixed-wing UAV is not a
fluid particle: it turns at most ω_max and climbs at most γ_c.  Where the flow bends faster
than that (a small obstacle met late, a box edge, the near-stagnation region on the upstream
face where the fixed tangent t(θ) pushes against the flow's own lean) the UAV overruns the
streamline and can cut into the surrogate and through the safety margin.  Measured on the
seeded Monte Carlo of ``tests/planner/test_ifds.py`` (point-mass 20 m/s, 30° bank, fixed (2, 2, 0)):
8 of 800 fields collide with the flow alone; with an unlimited turn rate only 1 does.

The guard is a predictive check in the spirit of the receding-horizon optimiser, but it never
changes the coefficients:

1. every planner cycle, roll the UAV out for the look-ahead (``HORIZON_T90``) along the flow
   under its turn, climb and altitude limits (:func:`flowtrack.planner.optimize.rollout.vehicle_step`, the
   optimiser's own vehicle model);
2. if the rollout stays outside every active surrogate, follow the flow (no intervention);
   when no surrogate is within reach of the look-ahead at all, no rollout is flown;
3. otherwise try escape manoeuvres: a full-rate turn to the left or right for τ seconds
   (τ from ``ESCAPE_T90``), then the flow again for the rest of the horizon.  The shortest
   τ whose rollout is clear wins; of its two sides the one turned last time if it is clear
   (hysteresis), else the one with the larger margin;
4. if nothing is clear, the candidate with the largest minimum margin wins.

The margin of a rollout is min over its points and the active obstacles of a lower bound of
the signed Euclidean distance to the surrogates (m, > 0 outside, < 0 inside), for every shape
(:mod:`flowtrack.planner.avoidance.margin`, with its proof); the rollouts and the decision run
in :mod:`flowtrack.planner.avoidance.guard_kernel`.  This module is the guard of one UAV: its
settings, its state between cycles and the Python side of its kernel call.

A rollout is *clear* when its margin exceeds −GRAZE_FRACTION × the safety margin: grazing the
inflated surrogate by less than a quarter of the margin that inflated it is not a threat (the
vehicle model of the rollout is not the vehicle), and treating it as one made the guard escape
needlessly (tower-and-dome with fixed coefficients: a 0.4 m graze of the surrogate set off an
escape and a 40 s excursion from the circle).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from flowtrack.planner.avoidance.guard_kernel import (
    GUARD_PARAMS,
    LGVF_SLICE,
    LIMITS_SLICE,
    guard_choose_packed,
)
from flowtrack.planner.avoidance.guard_lag import turn_accel
from flowtrack.planner.avoidance.obstacles import obstacle_set
from flowtrack.planner.optimize.packed import PackedObstacles
from flowtrack.planner.types import EscapeTurn, Fluid, StepLimits, UavLimits

# Times are in units of T90 = (π/2)/ω_max, the time a full-rate turn takes to swing the course
# by 90° (5.5 s at 20 m/s and 30° bank).  Look-ahead: 1.5 T90 (8.3 s, 167 m there), longer
# than the 90° swing itself, so a threat is seen while a turn away is still possible.
HORIZON_T90 = 1.5
# Escape turns tried, in T90: full-rate turn for this long, then the flow again.
ESCAPE_T90 = (0.2, 0.4, 0.6, 0.8, 1.1)
# Rollout step, s (4 m at 20 m/s: well inside a 10 m safety margin).
STEP_S = 0.2
# A rollout grazing a surrogate by less than this fraction of the safety margin is clear.
GRAZE_FRACTION = 0.25

_TURNS = {int(t): t for t in EscapeTurn}  # the kernel's sign → EscapeTurn, without Enum lookup


# guard_choose_packed's arguments before the coefficients (cycle, tpos, tvel, params, ovecs, oipow,
# oscal, oactive) and after them (s3, s1, escape_steps): arrays all.
GuardHead = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]
GuardTail = tuple[np.ndarray, np.ndarray, np.ndarray]


class GuardJob:
    """One cycle's guard problem but for the coefficients (:meth:`TurnGuard.prepare`): the
    arguments of :func:`guard_choose_packed` as ``head`` (before ``coeffs``) and ``tail``
    (after).  A kernel that runs the guard beside other work (flowtrack.planner.optimize.pso_kernel.
    evaluate_beside_guard) writes (sign, turn steps, flow margin, chosen margin) into
    ``result`` and sets ``key`` to the bytes of the coefficients it used."""

    __slots__ = ("head", "tail", "result", "key")

    def __init__(self, head: GuardHead, tail: GuardTail):
        self.head = head
        self.tail = tail
        self.result = np.zeros(4)
        self.key: bytes | None = None


@dataclass(frozen=True, slots=True)
class GuardDecision:
    """One cycle's guard decision: ``turn`` a full-rate escape turn or follow the flow;
    ``flow_margin`` and ``margin`` the rollout margins of the flow and of the chosen manoeuvre
    (see the module docstring; when the flow is clear, a lower bound of its margin that clears
    the tolerance, flowtrack.planner.avoidance.guard_kernel.guard_choose)."""

    turn: EscapeTurn
    flow_margin: float
    margin: float


class TurnGuard:
    """The guard of one UAV (keeps the side of its last escape, for hysteresis).

    Parameters
    ----------
    limits : the UAV's envelope (speed, turn rate from the bank limit, climb, altitude band).
    safety_margin_m : the margin the surrogates were inflated by; rollouts that graze them by
        less than GRAZE_FRACTION of it count as clear.
    roll_s : T_roll, s: the rollouts' course rate ramps to ω_max over this time
        (:mod:`flowtrack.planner.avoidance.guard_lag`); 0 (default) turns at once, the point mass.
    """

    def __init__(self, limits: UavLimits, safety_margin_m: float = 0.0, roll_s: float = 0.0):
        self.limits = limits
        self.tolerance_m = GRAZE_FRACTION * float(safety_margin_m)
        self.turn_accel = turn_accel(limits.max_turn_rate_rad_s, roll_s)
        self.dt = STEP_S
        t90 = 0.5 * math.pi / limits.max_turn_rate_rad_s
        self.n_steps = max(1, int(round(HORIZON_T90 * t90 / STEP_S)))
        self.escape_steps = np.array([max(1, int(round(f * t90 / STEP_S))) for f in ESCAPE_T90], dtype=np.int64)
        self.dpsi_max = limits.max_turn_rate_rad_s * STEP_S
        self.step_limits = StepLimits(
            float(limits.speed_mps),
            STEP_S,
            float(self.dpsi_max),
            float(limits.max_climb_rad),
            float(limits.max_dive_rad),
            float(limits.min_altitude_m),
            float(limits.max_altitude_m),
        )
        self.prev_sign = 0
        self.escaping = False  # whether the last decision was an escape turn that clears
        self.seconds = 0.0  # wall time inside prepare() and decide() (flowtrack bench: guard_us_per_cycle)
        self.decisions = 0  # decide() calls
        self.beside = 0  # of them, taken from a kernel that ran the guard beside other work
        self._static_key = None
        self._static: PackedObstacles | None = None
        self._params = np.zeros(len(GUARD_PARAMS))
        self._params[LIMITS_SLICE] = self.step_limits
        self._lgvf_in_params: tuple | None = None  # the lgvf tuple last written into _params
        self._vecs: np.ndarray | None = None
        self._scratch: tuple[np.ndarray, np.ndarray] | None = None

    def warm_up_job(self, pack) -> GuardJob | None:
        """A job of the kind :meth:`warm_up` decides (for another kernel's warm-up; the guard's
        state is kept), or None without obstacles."""
        if pack.size == 0:
            return None
        p = np.asarray(pack.centers[0], float) + np.array([0.0, 0.0, float(pack.axes[0, 2])]) * 1.5
        rows = np.zeros((self.n_steps + 1, 3))
        seconds = self.seconds
        job = self.prepare(
            p,
            0.0,
            0.0,
            Fluid.LGVF,
            rows,
            rows,
            (100.0, 50.0, 40.0, 0.2, 1.0, 0),
            pack,
            np.ones(pack.size, dtype=np.bool_),
        )
        self.seconds = seconds
        return job

    def warm_up(self, pack, coeffs: np.ndarray) -> None:
        """Compile (or load from numba's cache) the kernels now, so no cycle pays for it: one
        decision next to the first obstacle, for both fluids."""
        if pack.size == 0:
            return
        p = np.asarray(pack.centers[0], float) + np.array([0.0, 0.0, float(pack.axes[0, 2])]) * 1.5
        rows = np.zeros((self.n_steps + 1, 3))
        active = np.ones(pack.size, dtype=np.bool_)
        prev = self.prev_sign
        for fluid in Fluid:
            self.check(p, 0.0, 0.0, fluid, rows, rows, (100.0, 50.0, 40.0, 0.2, 1.0, 0), pack, coeffs, active)
        self.prev_sign = prev
        self.seconds = 0.0
        self.decisions = 0
        self.beside = 0

    def prepare(
        self,
        position_m,
        course_rad: float,
        climb_rad: float,
        fluid: Fluid,
        tpos: np.ndarray,
        tvel: np.ndarray,
        lgvf: tuple[float, float, float, float, float, int],
        pack,
        active: np.ndarray,
        turn_rate_rad_s: float = 0.0,
    ) -> GuardJob:
        """This cycle's problem, all but the coefficients (arguments as in :meth:`check`;
        ``turn_rate_rad_s`` the UAV's course rate now, CCW +, where the rollouts' rate ramps
        from when ``roll_s`` > 0)."""
        t0 = time.perf_counter()
        if self._static_key != pack.shape_version:
            made = PackedObstacles.of(obstacle_set(pack.centers, pack.axes, pack.exps, pack.yaw, pack.velocities))
            K = made.size
            # The kernel's own copy of the arrays: the static rows once, the centres and
            # velocities written in place each cycle (no allocation per cycle).
            self._static = made
            self._vecs = made.vecs.copy()
            self._scratch = (np.zeros((2, K, 3)), np.zeros((6, K)))
            self._static_key = pack.shape_version
        st, vecs, scratch = self._static, self._vecs, self._scratch
        assert st is not None and vecs is not None and scratch is not None  # made above for this shape version
        vecs[0] = pack.centers
        vecs[3] = pack.velocities
        if lgvf is not self._lgvf_in_params:  # the planner passes the same tuple every cycle
            self._params[LGVF_SLICE] = lgvf
            self._lgvf_in_params = lgvf
        s3, s1 = scratch
        p = position_m
        # A GuardCycle's fields in their order (x, y, z, course, climb, prev_sign, n_steps, fluid,
        # tolerance_m, turn_rate, turn_accel), from a plain tuple: the named tuple's own constructor costs more than the array.
        cycle = np.array(
            (
                p[0],
                p[1],
                p[2],
                course_rad,
                climb_rad,
                self.prev_sign,
                self.n_steps,
                int(fluid),
                self.tolerance_m,
                turn_rate_rad_s,
                self.turn_accel,
            ),
            float,
        )
        job = GuardJob(
            (cycle, tpos, tvel, self._params, vecs, st.ipow, st.scal, np.ascontiguousarray(active, dtype=np.bool_)),
            (s3, s1, self.escape_steps),
        )
        self.seconds += time.perf_counter() - t0
        return job

    def decide(self, job: GuardJob, coeffs: np.ndarray) -> GuardDecision:
        """The decision of ``job`` for the (K, 3) coefficients ``coeffs``: the result a kernel
        already computed beside other work when it was for these coefficients, else the
        guard's kernel now."""
        t0 = time.perf_counter()
        coeffs = np.ascontiguousarray(coeffs, float)
        if job.key is not None and job.key == coeffs.tobytes():
            r = job.result
            sign, flow, best = int(r[0]), float(r[2]), float(r[3])
            self.beside += 1
        else:
            sign, _, flow, best = guard_choose_packed(*job.head, coeffs, *job.tail)
        if sign != 0:
            self.prev_sign = int(sign)
        self.escaping = sign != 0 and best > -self.tolerance_m
        self.decisions += 1
        self.seconds += time.perf_counter() - t0
        return GuardDecision(_TURNS[sign], float(flow), float(best))

    def check(
        self,
        position_m,
        course_rad: float,
        climb_rad: float,
        fluid: Fluid,
        tpos: np.ndarray,
        tvel: np.ndarray,
        lgvf: tuple[float, float, float, float, float, int],
        pack,
        coeffs: np.ndarray,
        active: np.ndarray,
    ) -> GuardDecision:
        """Decide this cycle.  ``tpos``/``tvel`` (n_steps + 1, 3) predicted target at
        t_j = j·dt (``dt`` = :data:`STEP_S`), or the goal in row 0 for ``Fluid.SINK``;
        ``lgvf`` = (r_d, h*, H_s, tan γ_c, orbit sign, LgvfMode.code); ``pack`` the obstacle
        surrogates now."""
        return self.decide(
            self.prepare(position_m, course_rad, climb_rad, fluid, tpos, tvel, lgvf, pack, active), coeffs
        )
