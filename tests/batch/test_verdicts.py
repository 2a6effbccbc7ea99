"""The verdicts of flowtrack compare with known answers, on hand-made batches (no flight).

Each batch is a results.csv written from ResultRow objects, so the differences are exactly what
the test says: 3 pairs each 60 m worse, 20 pairs of the same noise, 20 pairs shifted by twice the
tolerance, 3 identical pairs, a metric only one batch has, a regression of a tracking metric only.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from flowtrack.sim.batch import compare
from flowtrack.sim.batch.rows import RESULTS_FILE, ResultRow, result_columns, write_sorted
from flowtrack.sim.batch.stats import min_wilcoxon_pairs, pairs_needed
from flowtrack.sim.batch.verdicts import Verdict, judge
from flowtrack.sim.run.results import Termination
from flowtrack.sim.tools.cli import main as flowtrack

BASE_CLEARANCE = 40.0
BASE_STANDOFF = 20.0  # standoff tolerance: 5 % of the base mean = 1 m


def row(i: int, **metrics) -> ResultRow:
    values = dict(
        collisions=0,
        min_clearance_m=BASE_CLEARANCE,
        standoff_error_rms_m=BASE_STANDOFF,
        standoff_error_max_m=40.0,
        height_error_rms_m=2.0,
        settle_time_s=50.0,
    )
    values.update(metrics)
    return ResultRow(
        index=i,
        run_id=f"s/seed={i}/point-mass",
        scenario="s",
        scenario_path="s.toml",
        seed_index=i,
        seed=i,
        model="point-mass",
        termination=Termination.COMPLETED,
        passed=True,
        **values,
    )


def write_batch(d: Path, rows: list[ResultRow]) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    write_sorted(d / RESULTS_FILE, result_columns(()), rows)
    return d


def metric(c: compare.Comparison, name: str) -> compare.MetricComparison:
    (sc,) = c.scenarios
    return next(m for m in sc.metrics if m.metric == name)


def pair_batches(tmp_path: Path, n: int, new_metrics, base_metrics=lambda i: {}) -> tuple[Path, Path]:
    base = write_batch(tmp_path / "base", [row(i, **base_metrics(i)) for i in range(n)])
    new = write_batch(tmp_path / "new", [row(i, **new_metrics(i)) for i in range(n)])
    return base, new


def test_three_pairs_each_60_m_worse_are_inconclusive_and_fail_the_gate(tmp_path, capsys):
    base, new = pair_batches(
        tmp_path,
        3,
        lambda i: {"min_clearance_m": BASE_CLEARANCE - 60.0 + 0.1 * i},
        lambda i: {"min_clearance_m": BASE_CLEARANCE + 0.1 * i},
    )
    c = compare.compare_batches(base, new)
    m = metric(c, "min_clearance_m")
    assert m.verdict is Verdict.INCONCLUSIVE and m.every_pair_worse
    assert m.why.startswith(
        "3 pairs: Wilcoxon cannot reach α = 0.05 below 6 pairs; every pair is worse by more than the tolerance"
    )
    assert m.pairs_needed == 6 and "about 6 pairs would reach α = 0.05" in m.why
    assert not c.passed and "consistent-regression rule" in c.gate_failures[0]
    assert flowtrack(["compare", str(base), str(new)]) == 1
    out = capsys.readouterr().out
    assert "min_clearance_m: inconclusive: 3 pairs: Wilcoxon cannot reach α = 0.05 below 6 pairs" in out
    assert "gate FAILED" in out and "unchanged" not in out


def test_twenty_pairs_of_the_same_noise_are_equivalent(tmp_path):
    rng = np.random.default_rng(7)
    noise = rng.normal(0.0, 0.2, size=(2, 20)).tolist()
    base, new = pair_batches(
        tmp_path,
        20,
        lambda i: {"standoff_error_rms_m": BASE_STANDOFF + noise[1][i]},
        lambda i: {"standoff_error_rms_m": BASE_STANDOFF + noise[0][i]},
    )
    c = compare.compare_batches(base, new)
    m = metric(c, "standoff_error_rms_m")
    assert m.verdict is Verdict.EQUIVALENT, m.why
    assert -m.tolerance < m.ci_low < m.ci_high < m.tolerance
    assert m.why == f"20 pairs: 95 % t-interval [{m.ci_low:.4g}, {m.ci_high:.4g}] inside ±{m.tolerance:.4g}"
    assert c.passed and c.scenarios[0].verdict is Verdict.EQUIVALENT


def test_twenty_pairs_shifted_by_twice_the_tolerance_regressed(tmp_path):
    rng = np.random.default_rng(8)
    noise = rng.normal(0.0, 0.2, size=20).tolist()
    base, new = pair_batches(tmp_path, 20, lambda i: {"min_clearance_m": BASE_CLEARANCE - 2.0 + noise[i]})
    c = compare.compare_batches(base, new)
    m = metric(c, "min_clearance_m")
    assert m.tolerance == 1.0 and m.verdict is Verdict.REGRESSED, m.why
    assert m.p_value < 0.05 and m.mean_diff == pytest.approx(-2.0 + np.mean(noise))
    assert not c.passed and c.scenarios[0].verdict is Verdict.REGRESSED


def test_three_equal_pairs_are_unchanged_and_the_only_unchanged(tmp_path):
    base, new = pair_batches(tmp_path, 3, lambda i: {})
    c = compare.compare_batches(base, new)
    assert {m.verdict for m in c.scenarios[0].metrics} == {Verdict.UNCHANGED}
    assert c.scenarios[0].verdict is Verdict.UNCHANGED and c.passed
    # One difference of a millimetre is no longer "unchanged": 3 pairs cannot show anything.
    base, new = pair_batches(tmp_path / "b", 3, lambda i: {"min_clearance_m": BASE_CLEARANCE + 0.001 * (i == 0)})
    m = metric(compare.compare_batches(base, new), "min_clearance_m")
    assert m.verdict is not Verdict.UNCHANGED


def test_a_metric_only_one_batch_has_is_unpaired(tmp_path, capsys):
    base, new = pair_batches(tmp_path, 4, lambda i: {}, lambda i: {"settle_time_s": None})
    c = compare.compare_batches(base, new)
    m = metric(c, "settle_time_s")
    assert m.verdict is Verdict.UNPAIRED and (m.pairs, m.missing_base) == (0, 4)
    assert m.why == "only the new batch has this metric (4 runs); no pair to compare"
    code = flowtrack(["compare", str(base), str(new), "--json"])
    data = json.loads(capsys.readouterr().out)
    (got,) = [x for x in data["scenarios"][0]["metrics"] if x["metric"] == "settle_time_s"]
    assert got["verdict"] == "unpaired" and code == 0


def test_a_regression_of_the_standoff_alone_fails_the_gate(tmp_path):
    """No collision, clearance identical: only standoff_error_rms_m doubles, on 6 pairs."""
    base, new = pair_batches(
        tmp_path,
        6,
        lambda i: {"standoff_error_rms_m": 2.0 * (BASE_STANDOFF + i)},
        lambda i: {"standoff_error_rms_m": BASE_STANDOFF + i},
    )
    c = compare.compare_batches(base, new)
    assert metric(c, "min_clearance_m").verdict is Verdict.UNCHANGED
    assert metric(c, "standoff_error_rms_m").verdict is Verdict.REGRESSED
    assert len(c.gate_failures) == 1 and "standoff_error_rms_m regressed" in c.gate_failures[0]
    # The same doubling on 3 pairs: inconclusive, and the consistent-regression rule still fails it.
    base, new = pair_batches(
        tmp_path / "three",
        3,
        lambda i: {"standoff_error_rms_m": 2.0 * (BASE_STANDOFF + i)},
        lambda i: {"standoff_error_rms_m": BASE_STANDOFF + i},
    )
    c = compare.compare_batches(base, new)
    assert metric(c, "standoff_error_rms_m").verdict is Verdict.INCONCLUSIVE
    assert c.gate_failures and "standoff_error_rms_m worse by more than" in c.gate_failures[0]


def test_strict_fails_on_any_inconclusive_gate_metric(tmp_path):
    # Worse on two pairs, better on one: inconclusive without a consistent regression.
    shift = [-5.0, -5.0, 3.0]
    base, new = pair_batches(tmp_path, 3, lambda i: {"min_clearance_m": BASE_CLEARANCE + shift[i]})
    assert metric(compare.compare_batches(base, new), "min_clearance_m").verdict is Verdict.INCONCLUSIVE
    assert compare.compare_batches(base, new).passed
    strict = compare.compare_batches(base, new, strict=True)
    assert not strict.passed and "inconclusive (--strict)" in strict.gate_failures[0]


@pytest.mark.parametrize(
    "args, message",
    [
        (["--alpha", "0.5"], "--alpha 0.5: must lie strictly between 0 and 0.5"),
        (["--alpha", "0"], "--alpha 0: must lie strictly between 0 and 0.5"),
        (["--alpha", "nan"], "--alpha nan: must lie strictly between 0 and 0.5"),
        (["--min-pairs", "0"], "--min-pairs 0: must be at least 1"),
        (["--min-pairs", "4"], "--min-pairs 4: refusing to judge: s (point-mass) has 3 pairs"),
    ],
)
def test_bad_options_are_one_line_usage_errors(tmp_path, capsys, args, message):
    base, new = pair_batches(tmp_path, 3, lambda i: {})
    assert flowtrack(["compare", str(base), str(new), *args]) == 2
    err = capsys.readouterr().err
    assert err == f"flowtrack compare: error: {message}\n"


def test_batches_without_a_common_pair_are_a_usage_error(tmp_path, capsys):
    base = write_batch(tmp_path / "base", [row(i) for i in range(3)])
    new = write_batch(tmp_path / "new", [row(i + 10) for i in range(3)])
    assert flowtrack(["compare", str(base), str(new)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "have no run in common" in err


def test_a_torn_last_row_is_left_out_and_said(tmp_path, capsys):
    base, new = pair_batches(tmp_path, 4, lambda i: {})
    results = new / RESULTS_FILE
    text = results.read_text()
    results.write_text(text[: text.rindex("\n", 0, len(text) - 1) + 1] + text.splitlines()[-1][:30])
    c = compare.compare_batches(base, new)
    assert c.scenarios[0].pairs == 3 and c.only_base == ("s/seed=3/point-mass",)
    assert c.notes == (f"{results}: the last row is torn (no line end); read up to its last complete row (3 rows)",)
    flowtrack(["compare", str(base), str(new)])
    assert f"flowtrack compare: warning: {c.notes[0]}" in capsys.readouterr().err


def test_judge_and_the_sample_sizes():
    assert min_wilcoxon_pairs(0.05) == 6 and min_wilcoxon_pairs(0.01) == 8  # 2/2**6 < 0.05 <= 2/2**5
    # An effect of one standard deviation at 80 % power: (1.96 + 0.84)**2 / (3/pi) = 8.2 -> 9 pairs.
    assert pairs_needed(1.0, 1.0, 0.1, 0.05) == 9
    # Inside the tolerance: the interval mean ± 1.96 sd / sqrt(n) fits in ±1 from n = 16 (sd 2, mean 0).
    assert pairs_needed(0.0, 2.0, 1.0, 0.05) == 16
    j = judge(np.array([0.5]), higher_is_better=True, tolerance=1.0, alpha=0.05)
    assert j.verdict is Verdict.INCONCLUSIVE and "1 pair: no interval" in j.why
    j = judge(np.array([]), higher_is_better=True, tolerance=1.0, alpha=0.05, why_none="x")
    assert (j.verdict, j.why) == (Verdict.INCONCLUSIVE, "0 pairs: x")
    j = judge(np.array([-3.0, -2.0, -4.0]), higher_is_better=False, tolerance=1.0, alpha=0.05)
    assert j.verdict is Verdict.INCONCLUSIVE and "every pair is better" in j.why and not j.every_pair_worse
    assert not math.isnan(j.ci_low)
