"""Flakiness: each bound's pass rate over seeds with a Wilson interval (check --repeat, pytest --flowtrack-repeat)."""

from __future__ import annotations

import math
import re

import pytest
from test_pytest_plugin import pytest_in
from test_shrink import HEAD, TOWER

from flowtrack.sim.batch.plan import derive_seed
from flowtrack.sim.run.loop import run_scenario
from flowtrack.sim.scenario.loader import load_scenario
from flowtrack.sim.search.flaky import judge, wilson
from flowtrack.sim.tools.cli import main

SEEDS = 6


def test_wilson_is_the_score_interval():
    z = 1.959963984540054
    for k, n in ((0, 6), (3, 6), (6, 6), (19, 20), (1, 1)):
        p = k / n
        centre = (p + z * z / (2 * n)) / (1 + z * z / n)
        half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
        lo, hi = wilson(k, n)
        assert lo == pytest.approx(max(0.0, centre - half), abs=1e-9)
        assert hi == pytest.approx(min(1.0, centre + half), abs=1e-9)


@pytest.mark.parametrize(
    "k, n, threshold, verdict",
    [
        (20, 20, 0.8, "passes"),  # [0.84, 1.00] above 0.8
        (6, 6, 0.8, "passes"),  # [0.61, 1.00] straddles, but every seed passed
        (19, 20, 0.8, "flaky"),  # [0.76, 0.99] straddles with a failure seen
        (3, 6, 0.5, "flaky"),
        (10, 20, 0.8, "fails"),  # [0.30, 0.70] below 0.8
        (0, 3, 0.1, "fails"),  # no seed passed
    ],
)
def test_a_bound_passes_fails_or_is_flaky_by_its_interval(k, n, threshold, verdict):
    lo, hi = wilson(k, n)
    assert judge(k, n, lo, hi, threshold) == verdict


@pytest.fixture(scope="module")
def split(tmp_path_factory):
    """The weak tower with the guard on (32 s), its clearance over 6 seeds, and a file whose
    min_clearance_m bound lies between the 3rd and 4th largest: 3 of 6 seeds pass it."""
    d = tmp_path_factory.mktemp("flaky")
    base = HEAD.format(duration_s=32.0, turn_guard="true").replace('name = "planted"', 'name = "split"') + TOWER
    src = d / "split.toml"
    src.write_text(base)
    values = sorted(
        (run_scenario(load_scenario(src, seed=derive_seed(5, k))).metrics.min_clearance_m for k in range(SEEDS)),
        reverse=True,
    )
    assert values[2] > values[3], values  # distinct around the split
    bound = 0.5 * (values[2] + values[3])
    src.write_text(base.replace("collisions = 0\n", f"collisions = 0\nmin_clearance_m = {bound!r}\n"))
    return src, bound


def test_check_repeat_reports_each_bounds_pass_rate_and_a_flaky_one(split, capsys):
    src, bound = split
    assert main(["check", str(src), "--repeat", str(SEEDS), "--pass-rate", "0.5"]) == 1
    out = capsys.readouterr().out
    assert out.startswith("FLAKY split [point-mass]: 6 seeds from the file's seed 5 (pass threshold 0.5)")
    row = next(line for line in out.splitlines() if line.strip().startswith("min_clearance_m >="))
    assert re.search(r"3/6\s+0\.50\s+\[0\.19, 0\.81\]\s+FLAKY$", row), row
    assert re.search(r"collisions <= 0\s+6/6\s+1\.00\s+\[0\.61, 1\.00\]\s+passes$", out, re.M), out
    assert "the interval straddles the pass threshold 0.5, so one seed passes or fails by chance" in out


def test_check_repeat_bad_values_are_one_line_exit_2(split, capsys):
    src, _ = split
    assert main(["check", str(src), "--repeat", "0"]) == 2
    assert capsys.readouterr().err == "flowtrack check: error: --repeat must be >= 1, got 0\n"


def test_pytest_repeat_marks_a_straddling_scenario_flaky_in_its_own_words(split):
    src, _ = split
    out = pytest_in(src.parent, src.name, "--flowtrack-repeat", str(SEEDS), "--flowtrack-pass-rate", "0.5", "-rA")
    text = out.stdout + out.stderr
    assert out.returncode == 1, text
    assert re.search(r"\b1 flaky\b", text), text
    assert "FLAKY: min_clearance_m >= " in text and "passed 3 of 6 seeds" in text
    # The same file with the bound 1 m below every seed's clearance passes.
    easy = src.with_name("easy.toml")
    easy.write_text(re.sub(r"min_clearance_m = \S+", "min_clearance_m = 1.0", src.read_text()))
    ok = pytest_in(src.parent, easy.name, "--flowtrack-repeat", "3")
    assert ok.returncode == 0 and re.search(r"\b1 passed\b", ok.stdout), ok.stdout + ok.stderr
