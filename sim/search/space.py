"""A family's encounters as points of the unit cube: the search space of ``flowtrack falsify``.

The generator (:mod:`flowtrack.sim.scenario.generate`) draws an encounter by asking a random generator for
numbers: positions, sizes, speeds, timings, which shape, how many obstacles.  Here the same
drawing code is handed a :class:`UnitDraws` instead, which answers each request from one
coordinate of a point ``u`` of ``[0, 1]^D`` through the inverse of the requested distribution
(``uniform(a, b)`` -> ``a + (b - a) u``, ``integers(a, b)`` -> ``a + floor((b - a) u)``,
``choice(seq)`` -> ``seq[floor(len u)]``, ``normal(m, s)`` -> ``m + s Phi^-1(u)``).  So every
point of the cube is an encounter of the family, within the family's own ranges, and a point
whose encounter breaks a fairness rule (:func:`flowtrack.sim.scenario.fairness.broken_rule`) is simply
not fair; the optimiser samples again (resampling infeasible points, as ``cma``'s
``ask_and_eval`` does).

Which coordinate answers a request is fixed by *where* in the drawing code the request is made
and how many times that place has asked before in this draw: the k-th obstacle's radius always
reads the same coordinate, whatever the shapes or the number of the obstacles before it.  One
coordinate is one parameter of the family.  :func:`layout` finds the places by drawing
:data:`PROBES` random points (a fixed generator: the same layout every time, for one version of
the drawing code); a place no probe reached reads :data:`PAST_END`.
"""

from __future__ import annotations

import functools
import json
import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from statistics import NormalDist
from types import FrameType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from flowtrack.sim.scenario.fairness import broken_rule
from flowtrack.sim.scenario.generate import FAMILIES, GenerateError, draw
from flowtrack.sim.scenario.overrides import apply_override

#: A coordinate is kept this far inside (0, 1) before an inverse distribution is applied, so that a
#: normal request stays within about 3.7 standard deviations and an index stays in range.
EDGE = 1e-4
#: The value a request at a place no probe reached reads (deterministic all the same).
PAST_END = 0.5
#: Random points drawn to find the places a family's drawing asks for numbers.
PROBES = 400

_NORMAL = NormalDist()
Key = tuple  # ((function, bytecode offset, occurrence), ... from draw() down to the request, element)
_DRAW = draw.__code__


class UnitDraws:
    """The random-generator methods :func:`flowtrack.sim.scenario.generate.draw` calls, answered from ``u``.

    A request's key is its call path from ``draw`` down: at each level the function, the bytecode
    offset of the call and its occurrence within the calling frame (the n-th call of ``_shape``
    from the obstacle loop, the n-th threat's ``uniform``), then the element of an array request.
    With ``slots`` None the coordinates are read in request order and every key asked is kept in
    :attr:`keys` (how :func:`layout` learns the places).
    """

    def __init__(self, u: ArrayLike, slots: Mapping[Key, int] | None = None):
        self.u = np.clip(np.asarray(u, dtype=float).reshape(-1), EDGE, 1.0 - EDGE)
        self.slots = slots
        self.keys: list[Key] = []
        self._count: dict[tuple, list] = {}
        self._alive: list = []  # the frames of this draw, held so that their ids stay unique

    def _path(self) -> tuple:
        chain: list[FrameType] = []
        f: FrameType | None = sys._getframe(3)  # the drawing code that called uniform/normal/integers/choice
        while f is not None:
            chain.append(f)
            if f.f_code is _DRAW:
                break
            f = f.f_back
        else:
            chain = chain[:1]  # not called from draw(): the calling place alone
        chain.reverse()
        self._alive.extend(chain)
        parts: list[tuple[str, int, int]] = []
        scope: tuple[int, ...] = ()
        for level, fr in enumerate(chain):
            scope = (*scope, id(fr))
            seen = self._count.setdefault((scope, fr.f_lasti), [])
            child = id(chain[level + 1]) if level + 1 < len(chain) else object()
            if not seen or seen[-1] != child:  # a new request, or a new call of the helper
                seen.append(child)
            parts.append((fr.f_code.co_name, fr.f_lasti, len(seen) - 1))
        return tuple(parts)

    def _next(self, n: int | None) -> np.ndarray:
        path = self._path()
        out = np.full(1 if n is None else int(n), PAST_END)
        for j in range(out.size):
            key = (path, j)
            if self.slots is None:
                if len(self.keys) < self.u.size:
                    out[j] = self.u[len(self.keys)]
                self.keys.append(key)
            elif key in self.slots:
                out[j] = self.u[self.slots[key]]
        return out

    def uniform(self, low: float = 0.0, high: float = 1.0, size: int | None = None):
        v = low + (high - low) * self._next(size)
        return float(v[0]) if size is None else v

    def normal(self, loc: float = 0.0, scale: float = 1.0, size: int | None = None):
        v = np.array([loc + scale * _NORMAL.inv_cdf(float(q)) for q in self._next(size)])
        return float(v[0]) if size is None else v

    def integers(self, low: int, high: int) -> int:
        return int(min(high - 1, low + math.floor((high - low) * float(self._next(None)[0]))))

    def choice(self, options: Sequence[Any]):
        options = list(options)
        return options[min(len(options) - 1, math.floor(len(options) * float(self._next(None)[0])))]


def _family(family: str):
    if family not in FAMILIES:
        raise GenerateError(f"unknown family {family!r}; `flowtrack generate --list` names them")
    return FAMILIES[family]


@functools.lru_cache(maxsize=None)
def layout(family: str) -> dict[Key, int]:
    """Coordinate of every place (and occurrence) where a draw of ``family`` asks for a number,
    found over the all-high point, the all-low point and :data:`PROBES` random points."""
    fam = _family(family)
    probe = np.random.default_rng(20_260_101)
    big = 1024
    keys: set[Key] = set()
    for p in [np.ones(big), np.zeros(big), *probe.uniform(size=(PROBES, big))]:
        rng = UnitDraws(p)
        draw(fam, rng, "probe", 0)  # type: ignore[arg-type]  # UnitDraws duck-types the np.random.Generator methods draw() calls
        keys.update(rng.keys)
    return {k: i for i, k in enumerate(sorted(keys))}


def dimension(family: str) -> int:
    """D, the number of coordinates of ``family``'s cube."""
    return len(layout(family))


def encounter(family: str, u: ArrayLike, name: str, seed: int, overrides: Mapping[str, Any] | None = None) -> dict:
    """The raw scenario table of point ``u`` of ``family``, with ``overrides`` (dotted keys) set."""
    raw = draw(_family(family), UnitDraws(u, layout(family)), name, seed)  # type: ignore[arg-type]  # UnitDraws duck-types the np.random.Generator methods draw() calls
    return with_overrides(raw, overrides, Path(f"{name}.toml"))


def with_overrides(raw: dict, overrides: Mapping[str, Any] | None, file: Path) -> dict:
    """A copy of ``raw`` with every dotted-key override applied (as ``--set`` would)."""
    out = json.loads(json.dumps(raw))
    for key, value in (overrides or {}).items():
        apply_override(out, key, value, file)
    return out


def unfair_rule(raw: dict, file: Path) -> str | None:
    """The fairness rule the table breaks (None when it is a fair encounter)."""
    from flowtrack.sim.scenario.loader import parse_scenario

    return broken_rule(parse_scenario(json.loads(json.dumps(raw)), file))
