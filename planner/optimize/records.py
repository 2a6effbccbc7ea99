"""Named records the optimiser's kernels take (numba types a NamedTuple field by field, so a
kernel reads ``prob.lim.V0`` at the cost of a local variable, and no kernel needs a long list
of positional parameters)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from flowtrack.planner.optimize.staged import N_WORK
from flowtrack.planner.types import CostWeights, LgvfParams, ObstacleSet, StepLimits


class RolloutProblem(NamedTuple):
    """One rollout batch's problem, everything but the candidates (docs/method.md §6.4).

    ``p0`` (3,) m ENU, ``course0``, ``climb0`` rad: the UAV now; ``n_steps``: N;
    ``tpos``, ``tvel`` (≥ N+1, 3): the predicted target at t_j = j·dt (m, m/s ENU);
    ``lim``: the vehicle model; ``lgvf``: the field; ``w``: the cost weights;
    ``obs``: the obstacle surrogates (centres move as c + v t).
    """

    p0: np.ndarray
    course0: float
    climb0: float
    n_steps: int
    tpos: np.ndarray
    tvel: np.ndarray
    lim: StepLimits
    lgvf: LgvfParams
    w: CostWeights
    obs: ObstacleSet


class RolloutBuffers(NamedTuple):
    """Scratch and outputs of :func:`evaluate_batch` for P particles, N+1 rows, K obstacles
    (``work`` (N_WORK, P): the staged evaluation's columns, rows W_*).

    Per-particle state lives in columns (P,) and per-obstacle terms in (K, P) arrays, so every
    inner loop runs over particles on contiguous memory.  Outputs: ``path`` (P, N+1, 3) m,
    ``course``/``climb`` (P, N+1) rad, ``gamma`` (P, N+1, K), ``infl`` (P, K), ``costs``,
    ``avoid`` (P,) (J and its J_avoid part).
    """

    rho0: np.ndarray
    sigma0: np.ndarray
    ct: np.ndarray
    st: np.ndarray
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    psi: np.ndarray
    gmm: np.ndarray
    ux: np.ndarray
    uy: np.ndarray
    uz: np.ndarray
    perx: np.ndarray
    pery: np.ndarray
    perz: np.ndarray
    gam: np.ndarray
    omega: np.ndarray
    centers: np.ndarray
    track: np.ndarray
    alt: np.ndarray
    smooth: np.ndarray
    path: np.ndarray
    course: np.ndarray
    climb: np.ndarray
    gamma: np.ndarray
    infl: np.ndarray
    costs: np.ndarray
    avoid: np.ndarray
    work: np.ndarray


def rollout_buffers(P: int, N1: int, K: int) -> RolloutBuffers:
    """Zeroed :class:`RolloutBuffers` (allocate once, reuse for every batch of ≤ P particles)."""
    return RolloutBuffers(
        rho0=np.zeros((K, P)),
        sigma0=np.zeros((K, P)),
        ct=np.zeros((K, P)),
        st=np.zeros((K, P)),
        x=np.zeros(P),
        y=np.zeros(P),
        z=np.zeros(P),
        psi=np.zeros(P),
        gmm=np.zeros(P),
        ux=np.zeros(P),
        uy=np.zeros(P),
        uz=np.zeros(P),
        perx=np.zeros((K, P)),
        pery=np.zeros((K, P)),
        perz=np.zeros((K, P)),
        gam=np.zeros((K, P)),
        omega=np.zeros((K, P)),
        centers=np.zeros((K, 3)),
        track=np.zeros(P),
        alt=np.zeros(P),
        smooth=np.zeros(P),
        path=np.zeros((P, N1, 3)),
        course=np.zeros((P, N1)),
        climb=np.zeros((P, N1)),
        gamma=np.zeros((P, N1, K)),
        infl=np.zeros((P, K)),
        costs=np.zeros(P),
        avoid=np.zeros(P),
        work=np.zeros((N_WORK, P)),
    )


class Bounds(NamedTuple):
    """The search box of D decision variables: ``lower``, ``upper`` (D,), and ``periodic`` (D,)
    bool (those wrap in [lower, upper): θ)."""

    lower: np.ndarray
    upper: np.ndarray
    periodic: np.ndarray


class Swarm(NamedTuple):
    """A PSO's initial swarm and every random number it draws (flowtrack.planner.optimize.pso.
    pso_start): positions ``x`` and velocities ``v`` (P, D), updated in place by the kernel, and
    ``rand`` (max(iterations − 1, 0), 2, P, D): r1, r2 of each iteration after the first."""

    x: np.ndarray
    v: np.ndarray
    rand: np.ndarray


class SearchSettings(NamedTuple):
    """The scalars of one full optimisation's search (flowtrack.planner.optimize.search):
    ``n_screen_seeds`` best screened points seed the swarm; ``n_iterations`` of the swarm;
    ``refine_budget`` work units of the whole search, ``per_rollout`` those of one rollout;
    ``max_refine_iterations`` of the compass refinement from at most ``refine_starts`` starts,
    its first step ``refine_step`` of each variable's range."""

    n_screen_seeds: int
    n_iterations: int
    refine_budget: int
    per_rollout: int
    max_refine_iterations: int
    refine_starts: int
    refine_step: float
