"""Fuzz suite (fixed seeds, well under a minute): mutations of every bundled scenario and random
``--set`` paths through the loader and a short flight.  The contract: refused with one line
(exit 2, no traceback), or flown to an honest result (a pass has only finite flight metrics).
The long campaign is tests/support/fuzz_campaign.py."""

from __future__ import annotations

import random

import fuzzgen
import pytest

from flowtrack.sim.tools import cli

MUTATIONS_PER_SCENARIO = 20
SETS_PER_SCENARIO = 6
FLIGHT_S = 1.0


@pytest.mark.parametrize("source", fuzzgen.SCENARIOS, ids=lambda p: p.stem)
def test_mutated_scenarios_keep_the_contract(source, tmp_path):
    rng = random.Random(f"fuzz-{source.stem}")
    raw = fuzzgen.load_raw(source)
    outcomes = []
    for i in range(MUTATIONS_PER_SCENARIO):
        path = tmp_path / f"{source.stem}.toml"
        if i % 4 == 3:
            path.write_bytes(fuzzgen.text_mutation(source.read_text(), rng))
        else:
            path.write_text(fuzzgen.to_toml(fuzzgen.mutate(raw, rng)), encoding="utf-8")
        outcomes.append(fuzzgen.check_case(path, [], tmp_path / f"out{i}", max_flight_s=FLIGHT_S))
    path = tmp_path / f"{source.stem}.toml"
    path.write_text(source.read_text())
    for i in range(SETS_PER_SCENARIO):
        sets = [fuzzgen.random_set(raw, rng)]
        outcomes.append(fuzzgen.check_case(path, sets, tmp_path / f"set{i}", max_flight_s=FLIGHT_S))
    # Every case ended in an answer of the contract, and the fixed seeds reach both answers here:
    # a mutated file that is refused, and one that loads and flies.
    kinds = {o.split(":")[0] for o in outcomes}
    assert kinds <= {"refused", "passed", "failed"}, outcomes
    assert "refused" in kinds and kinds & {"passed", "failed"}, outcomes


def test_the_generator_exercises_both_answers(tmp_path):
    """The suite is only worth something if mutations both load and get refused."""
    rng = random.Random(7)
    source = fuzzgen.ROOT / "scenarios" / "narrow-gap.toml"
    raw = fuzzgen.load_raw(source)
    seen = set()
    for i in range(40):
        path = tmp_path / "narrow-gap.toml"
        path.write_text(fuzzgen.to_toml(fuzzgen.mutate(raw, rng)), encoding="utf-8")
        seen.add(fuzzgen.check_case(path, [], tmp_path / f"o{i}", max_flight_s=0.5).split(":")[0])
    assert {"refused", "failed"} <= seen or {"refused", "passed"} <= seen


@pytest.mark.parametrize("seed", range(6))
def test_random_sets_through_the_command_line(seed, tmp_path, capsys):
    """The same through ``flowtrack run``: the status is 0, 1 or 2, an error is one line."""
    rng = random.Random(f"cli-{seed}")
    source = rng.choice(fuzzgen.SCENARIOS)
    raw = fuzzgen.load_raw(source)
    argv = ["run", str(source), "--no-rrd", "--out", str(tmp_path / "o")]
    for _ in range(rng.randint(1, 2)):
        argv += ["--set", fuzzgen.random_set(raw, rng)]
    argv += ["--set", "duration_s=0.5"]
    code = cli.main(argv)
    err = capsys.readouterr().err
    assert code in (0, 1, 2)
    errors = [line for line in err.splitlines() if ": error: " in line]
    assert "Traceback" not in err
    assert (code == 2) == (len(errors) == 1), err
