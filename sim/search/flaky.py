"""How flaky is a scenario: each bound's pass rate over N seeds, with a Wilson 95 % interval.

``flowtrack check SCENARIO --repeat N`` flies the file's own seed and N - 1 more drawn from it
(``derive_seed(seed, k)``, the seeds of ``flowtrack batch --seeds N`` and of the pytest plugin's
``--flowtrack-seeds N``) on the batch engine, and reports per bound (and for "the run completed")
how many seeds passed, the rate and its Wilson score interval (``scipy.stats.binomtest``).

Against a pass threshold p0 (``--pass-rate``, default :data:`DEFAULT_PASS_RATE`) a bound
*passes* when its interval lies at or above p0 (or every seed passed), *fails* when the interval
lies below p0 (or no seed passed), and is *flaky* when the interval straddles p0 with passes and
failures both seen: more seeds would be needed to tell, and one seed passes or fails by chance.
A scenario fails when a bound fails, else is flaky when a bound is, else passes.  The pytest
plugin's ``--flowtrack-repeat N`` judges each scenario item the same way and reports a flaky one
as FLAKY (a failure, in its own words, with the rates).
"""

from __future__ import annotations

import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

CONFIDENCE = 0.95
DEFAULT_PASS_RATE = 0.8
COMPLETED = "completed"


def wilson(k: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Wilson score interval of a pass rate of ``k`` in ``n`` (n >= 1)."""
    from scipy.stats import binomtest

    ci = binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)


@dataclass(frozen=True, slots=True)
class BoundRate:
    key: str
    label: str  # "min_clearance_m >= 8", "completed"
    passed: int
    runs: int
    low: float
    high: float
    verdict: str  # passes | fails | flaky

    @property
    def rate(self) -> float:
        return self.passed / self.runs


def judge(k: int, n: int, low: float, high: float, threshold: float) -> str:
    if low >= threshold or k == n:
        return "passes"
    if high < threshold or k == 0:
        return "fails"
    return "flaky"


def bound_label(key: str, bound: float) -> str:
    return f"{key} {'>=' if key.startswith('min_') else '<='} {bound:g}"


def rates(outcomes: Sequence[dict[str, bool]], labels: dict[str, str], threshold: float) -> list[BoundRate]:
    """Per key of ``labels`` (``completed`` first, then the bounds): its rate over ``outcomes``
    (one dict key -> passed per seed; a key a seed did not report counts as failed)."""
    out = []
    n = len(outcomes)
    for key, label in labels.items():
        k = sum(bool(o.get(key, False)) for o in outcomes)
        lo, hi = wilson(k, n)
        out.append(BoundRate(key, label, k, n, lo, hi, judge(k, n, lo, hi, threshold)))
    return out


def verdict(bounds: Sequence[BoundRate]) -> str:
    kinds = {b.verdict for b in bounds}
    return "fails" if "fails" in kinds else "flaky" if "flaky" in kinds else "passes"


def table(bounds: Sequence[BoundRate], threshold: float) -> list[str]:
    rows = [("bound", "passed", "rate", "95 % Wilson", "verdict")]
    for b in bounds:
        word = {"passes": "passes", "fails": "FAILS", "flaky": "FLAKY"}[b.verdict]
        if b.verdict == "passes" and b.low < threshold:
            word += f" (every seed; {b.runs} seeds too few to show a rate >= {threshold:g})"
        rows.append((b.label, f"{b.passed}/{b.runs}", f"{b.rate:.2f}", f"[{b.low:.2f}, {b.high:.2f}]", word))
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    return ["  ".join(c.ljust(w) for c, w in zip(r[:4], widths)) + "  " + r[4] for r in rows]


def explain(bounds: Sequence[BoundRate], threshold: float) -> str:
    """One sentence on why a scenario is flaky or fails, in its own words."""
    v = verdict(bounds)
    bad = [b for b in bounds if b.verdict != "passes"]
    parts = "; ".join(
        f"{b.label} passed {b.passed} of {b.runs} seeds (Wilson 95 % [{b.low:.2f}, {b.high:.2f}])" for b in bad
    )
    if v == "flaky":
        return (
            f"FLAKY: {parts}: the interval straddles the pass threshold {threshold:g}, so one seed passes "
            f"or fails by chance"
        )
    if v == "fails":
        return f"FAILS: {parts}: below the pass threshold {threshold:g}"
    return f"passes: every bound at or above the pass threshold {threshold:g}"


def labels_for(scenario) -> dict[str, str]:
    """``completed`` and every ``[expect]`` bound the scenario sets, with its text."""
    from flowtrack.sim.batch.rows import EXPECT_KEYS

    out = {COMPLETED: "the run completes"}
    for key in EXPECT_KEYS:
        bound = getattr(scenario.expect, key)
        if bound is not None:
            out[key] = bound_label(key, bound)
    return out


def outcome_of_result(result) -> dict[str, bool]:
    from flowtrack.sim.run.results import Termination

    return {COMPLETED: result.termination is Termination.COMPLETED, **{e.key: e.passed for e in result.expectations}}


def outcome_of_row(row) -> dict[str, bool]:
    return {COMPLETED: row.completed, **row.expect}


# ----------------------------------------------------------------------------------------------
# flowtrack check --repeat N
# ----------------------------------------------------------------------------------------------
def check_repeat(
    paths: Sequence[Path], repeat: int, model: str | None, threshold: float, workers: int | None = None
) -> int:
    """Fly each scenario with ``repeat`` seeds and print its rates; 0 when all pass, 1 otherwise."""
    from flowtrack.sim.batch.engines import run_batch
    from flowtrack.sim.batch.plan import plan_batch
    from flowtrack.sim.scenario.loader import load_scenario

    scenarios = [load_scenario(p, model=model) for p in paths]
    plan = plan_batch([str(p) for p in paths], seeds=repeat, models=[model])
    with tempfile.TemporaryDirectory(prefix="flowtrack-repeat-") as tmp:
        outcome = run_batch(plan, Path(tmp) / "batch", workers=workers, progress=sys.stderr.isatty())
    if outcome.interrupted:
        raise KeyboardInterrupt
    bad = 0
    for path, scenario in zip(paths, scenarios):
        rows = [r for r in outcome.rows if r.scenario_path == str(Path(path).resolve())]
        bounds = rates([outcome_of_row(r) for r in rows], labels_for(scenario), threshold)
        v = verdict(bounds)
        print(
            f"{v.upper() if v != 'passes' else 'PASS'} {scenario.name} [{scenario.uav.model}]: {len(rows)} seeds "
            f"from the file's seed {scenario.seed} (pass threshold {threshold:g})"
        )
        print("\n".join("    " + line for line in table(bounds, threshold)))
        if v != "passes":
            print(f"    {explain(bounds, threshold)}")
        bad += v != "passes"
    print(f"{len(scenarios) - bad} passed, {bad} flaky or failed")
    return 1 if bad else 0


# ----------------------------------------------------------------------------------------------
# pytest --flowtrack-repeat N
# ----------------------------------------------------------------------------------------------
class ScenarioFlaky(Exception):
    """A scenario item whose pass-rate interval straddles the threshold (the message is the report)."""


def repeated_problems(item, repeat: int, threshold: float) -> tuple[str, str] | None:
    """Fly ``item``'s scenario with ``repeat`` seeds from its seed; None when it passes, else
    (verdict, report)."""
    from flowtrack.sim.batch.plan import derive_seed
    from flowtrack.sim.run.loop import run_scenario
    from flowtrack.sim.scenario.loader import load_scenario

    scenario = load_scenario(item.path, model=item.model)
    outcomes = [
        outcome_of_result(run_scenario(load_scenario(item.path, model=item.model, seed=derive_seed(item.seed, k))))
        for k in range(repeat)
    ]
    bounds = rates(outcomes, labels_for(scenario), threshold)
    v = verdict(bounds)
    if v == "passes":
        return None
    head = f"{item.path.name} [{scenario.uav.model}, {repeat} seeds from {item.seed}]: {explain(bounds, threshold)}"
    return v, "\n".join([head, *("  " + line for line in table(bounds, threshold))])


class FlakyReport:
    """pytest hooks: a flaky scenario item is reported as FLAKY, not as a plain failure."""

    @staticmethod
    def pytest_report_teststatus(report, config):
        if report.when == "call" and report.failed and "FLAKY:" in str(report.longrepr).split("\n", 1)[0]:
            return "flaky", "~", "FLAKY"
        return None

    @staticmethod
    def pytest_terminal_summary(terminalreporter):
        """The flaky items' reports (pytest lists only its own categories' failures)."""
        reports = terminalreporter.stats.get("flaky", [])
        if reports:
            terminalreporter.write_sep("=", "FLAKY scenarios (pass or fail by chance)")
            for report in reports:
                terminalreporter.write_line(str(report.longrepr))
