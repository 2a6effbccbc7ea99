"""How ``flowtrack falsify`` proposes candidates: CMA-ES over the family's unit cube, or the
family's own random draws (the baseline with the same budget).

Both hand out generations of ``popsize`` fair encounters; generation ``g`` holds the evaluations
``g * popsize ...``.  The CMA search's generation 0 is a random design (points drawn uniformly
from the family's cube ``[0, 1]^D``, :mod:`.space`); CMA-ES (the ``cma`` package) then starts
from the worst of them and samples the cube around its mean; a point whose encounter breaks a fairness rule is replaced by a fresh sample
(as ``cma``'s ``ask_and_eval`` resamples infeasible points) and never flown.  Its state is pickled
after every ``ask`` (``cma-state.pkl``, written by rename), so an interrupted search resumes with
the same generation, the same points and the same random stream.  The random search needs no
state: candidate ``i`` is draw ``i`` of the family and seed, drawn as ``flowtrack generate`` draws
it (the same files, but for the name and the ``--set`` values).
"""

from __future__ import annotations

import os
import pickle
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from flowtrack.sim.scenario.generate import FAMILIES, MAX_ATTEMPTS, draw, encounter_rng
from flowtrack.sim.search.space import dimension, encounter, unfair_rule, with_overrides

#: objective name -> (metric column, sign): the score minimised is sign * metric.
OBJECTIVES: dict[str, tuple[str, float]] = {
    "min_clearance": ("min_clearance_m", 1.0),
    "standoff": ("standoff_error_rms_m", -1.0),
}

STATE_FILE = "cma-state.pkl"
#: The initial step of CMA-ES, as a share of the unit cube's side.
DEFAULT_SIGMA0 = 0.2


class SearchError(ValueError):
    """A search that cannot go on (no fair encounter near the search's mean, a state file that is no state)."""


@dataclass(frozen=True, slots=True)
class Candidate:
    eval: int
    id: str
    generation: int
    raw: dict
    draws: int


@dataclass(frozen=True, slots=True)
class Setup:
    family: str
    seed: int
    budget: int
    popsize: int
    overrides: Mapping[str, Any]
    out_dir: Path

    def size(self, g: int) -> int:
        """How many candidates generation ``g`` holds (the last one may be cut by the budget)."""
        return max(0, min(self.popsize, self.budget - g * self.popsize))

    def name(self, tag: str, index: int) -> str:
        return f"{self.family}-{tag}{self.seed}-{index:04d}"


class RandomSearch:
    """Draw ``i`` of the family, as the generator draws it (fair by rejection, rule by rule)."""

    tag, label = "r", "random"

    def __init__(self, setup: Setup):
        self.s = setup

    def start(self, done: set[str]) -> int:
        g = 0
        while self.s.size(g) and all(
            self.s.name(self.tag, g * self.s.popsize + k) in done for k in range(self.s.size(g))
        ):
            g += 1
        return g

    def candidates(self, g: int) -> list[Candidate]:
        out = []
        for k in range(self.s.size(g)):
            i = g * self.s.popsize + k
            name = self.s.name(self.tag, i)
            for attempt in range(MAX_ATTEMPTS):
                raw = draw(
                    FAMILIES[self.s.family],
                    encounter_rng(self.s.family, self.s.seed, i, attempt),
                    name,
                    self.s.seed + i,
                )
                raw = with_overrides(raw, self.s.overrides, self.s.out_dir / f"{name}.toml")
                if unfair_rule(raw, self.s.out_dir / f"{name}.toml") is None:
                    out.append(Candidate(i, name, g, raw, attempt + 1))
                    break
            else:
                raise SearchError(f"family {self.s.family}: no fair draw for candidate {i} in {MAX_ATTEMPTS} attempts")
        return out

    def tell(self, g: int, scores: list[float]) -> None:
        pass


class CmaSearch:
    """CMA-ES over the unit cube of the family (:mod:`.space`), minimising the score."""

    tag, label = "f", "cma"

    def __init__(self, setup: Setup, sigma0: float = DEFAULT_SIGMA0):
        self.s = setup
        self.sigma0 = sigma0
        self.dim = dimension(setup.family)
        self.path = setup.out_dir / STATE_FILE
        self.g = -1
        self.es: Any = None
        self.X: list[np.ndarray] = []
        self.draws: list[int] = []

    # -- state ---------------------------------------------------------------------------------
    def _save(self) -> None:
        tmp = self.path.with_name(f".{self.path.name}.tmp")
        tmp.write_bytes(pickle.dumps({"generation": self.g, "es": self.es, "X": self.X, "draws": self.draws}))
        os.replace(tmp, self.path)

    def _load(self) -> None:
        try:
            state = pickle.loads(self.path.read_bytes())
            self.g, self.es, self.X, self.draws = state["generation"], state["es"], state["X"], state["draws"]
        except Exception as exc:  # a file that is not this program's pickle
            raise SearchError(
                f"{self.path}: not a falsify search state ({type(exc).__name__}); cannot resume"
            ) from None

    def start(self, done: set[str]) -> int:
        if self.path.is_file():
            self._load()
            return self.g
        # Generation 0 is a random design: fair points drawn uniformly from the cube.  CMA-ES
        # starts from the worst of them (its mean) once their scores are in.
        rs = np.random.RandomState(zlib.crc32(f"{self.s.family}/{self.s.seed}".encode()))
        self.g, self.es = 0, rs
        self._ask()
        return 0

    def _fair(self, u: np.ndarray, name: str) -> dict | None:
        raw = encounter(self.s.family, u, name, self.s.seed, self.s.overrides)
        return raw if unfair_rule(raw, self.s.out_dir / f"{name}.toml") is None else None

    def _sample(self, k: int | None) -> list[np.ndarray]:
        if isinstance(self.es, np.random.RandomState):  # generation 0
            return list(self.es.uniform(size=(self.s.popsize if k is None else k, self.dim)))
        return list(self.es.ask() if k is None else self.es.ask(k))

    def _ask(self) -> None:
        X = self._sample(None)
        draws = []
        for k in range(len(X)):
            name = self.s.name(self.tag, self.g * self.s.popsize + k)
            n = 1
            while self._fair(X[k], name) is None:
                if n >= MAX_ATTEMPTS:
                    raise SearchError(
                        f"family {self.s.family}: no fair encounter in {MAX_ATTEMPTS} samples (generation {self.g})"
                    )
                X[k] = self._sample(1)[0]
                n += 1
            draws.append(n)
        self.X, self.draws = X, draws
        self._save()

    # -- generations ---------------------------------------------------------------------------
    def candidates(self, g: int) -> list[Candidate]:
        if g != self.g:
            raise SearchError(f"{self.path}: holds generation {self.g}, not {g}")
        out = []
        for k in range(self.s.size(g)):
            i = g * self.s.popsize + k
            name = self.s.name(self.tag, i)
            out.append(
                Candidate(
                    i, name, g, encounter(self.s.family, self.X[k], name, self.s.seed, self.s.overrides), self.draws[k]
                )
            )
        return out

    def tell(self, g: int, scores: list[float]) -> None:
        """Tell the scores of a whole generation and ask the next (none after the budget's last)."""
        if len(scores) < len(self.X):  # the budget's last, cut generation: nothing follows it
            return
        if isinstance(self.es, np.random.RandomState):  # after the random design: start CMA-ES
            import cma

            x0 = self.X[int(np.argmin(scores))]
            # The sampler's own normal stream (not numpy's global one), pickled with the state.
            self.es = cma.CMAEvolutionStrategy(
                x0,
                self.sigma0,
                {
                    "bounds": [0.0, 1.0],
                    "popsize": self.s.popsize,
                    "randn": self.es.randn,
                    "seed": float("nan"),
                    "verbose": -9,
                },
            )
        else:
            self.es.tell(self.X, scores)
        self.g = g + 1
        if self.s.size(self.g):
            self._ask()


def make_search(kind: str, setup: Setup, sigma0: float = DEFAULT_SIGMA0):
    return CmaSearch(setup, sigma0) if kind == "cma" else RandomSearch(setup)
