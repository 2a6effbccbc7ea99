"""The ``--until`` condition of ``flowtrack shrink``: what "it still fails" means, as metric comparisons.

Grammar: ``TERM (and|or TERM)*`` where ``TERM`` is ``METRIC OP NUMBER`` (``OP`` one of
``< <= > >= == !=``; ``METRIC`` a scalar metric of the run, as in ``metrics.json``) or the word
``failed`` (the run missed an ``[expect]`` bound or did not complete).  ``and`` binds tighter than
``or``.  A metric the run has no value for (null, or not finite) makes its comparison false: a
run that did not measure the failure does not show it.
"""

from __future__ import annotations

import math
import operator
import re
from dataclasses import dataclass

from flowtrack.sim.batch.rows import METRIC_COLUMNS

METRICS = tuple(m for m in METRIC_COLUMNS if m != "min_clearance_by_obstacle_m")
_OPS = {"<=": operator.le, ">=": operator.ge, "==": operator.eq, "!=": operator.ne, "<": operator.lt, ">": operator.gt}
_TERM = re.compile(
    r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(<=|>=|==|!=|<|>)\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*$"
)


class UntilError(ValueError):
    """An ``--until`` text that does not parse (the message is one line)."""


@dataclass(frozen=True, slots=True)
class Term:
    metric: str  # a metric name, or "failed"
    op: str = ""
    number: float = 0.0

    def holds(self, result) -> bool:
        if self.metric == "failed":
            return not result.passed
        value = getattr(result.metrics, self.metric)
        if value is None or not math.isfinite(float(value)):
            return False
        return bool(_OPS[self.op](float(value), self.number))

    def describe(self, result) -> str:
        if self.metric == "failed":
            return f"failed {not result.passed}"
        value = getattr(result.metrics, self.metric)
        return f"{self.metric} {'null' if value is None else f'{float(value):.4g}'}"


@dataclass(frozen=True, slots=True)
class Until:
    text: str
    any_of: tuple[tuple[Term, ...], ...]  # or of ands

    def holds(self, result) -> bool:
        return any(all(t.holds(result) for t in group) for group in self.any_of)

    def describe(self, result) -> str:
        """The values the condition reads, e.g. ``collisions 1, min_clearance_m -3.2``."""
        seen: dict[str, str] = {}
        for group in self.any_of:
            for t in group:
                seen.setdefault(t.metric, t.describe(result))
        return ", ".join(seen.values())


def parse_until(text: str) -> Until:
    """Parse ``text`` (see the module docstring); :class:`UntilError` names what is wrong."""
    hint = 'expected METRIC OP NUMBER such as "collisions > 0", or "failed", joined by and/or'
    if not text.strip():
        raise UntilError(f"--until {text!r}: empty; {hint}")
    groups = []
    for disjunct in re.split(r"\s+or\s+", text.strip()):
        terms = []
        for part in re.split(r"\s+and\s+", disjunct):
            if part.strip() == "failed":
                terms.append(Term("failed"))
                continue
            m = _TERM.match(part)
            if m is None:
                raise UntilError(f"--until {text!r}: cannot read {part.strip()!r}; {hint}")
            metric, op, number = m.groups()
            if metric not in METRICS:
                raise UntilError(f"--until {text!r}: {metric!r} is not a metric; give one of {', '.join(METRICS)}")
            terms.append(Term(metric, op, float(number)))
        groups.append(tuple(terms))
    return Until(text, tuple(groups))
