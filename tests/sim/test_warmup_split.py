"""`flowtrack warmup --jobs N` shares the planner's warm-up steps out between processes
(flowtrack.sim.tools.warmup_split): each step runs once, in the process that claims it first."""

from __future__ import annotations

import pytest

from flowtrack.sim.tools import warmup_split


def test_process_k_of_n_starts_at_step_k_times_len_over_n_and_goes_round():
    assert warmup_split.claim_order(7, 0, 2) == [0, 1, 2, 3, 4, 5, 6]
    assert warmup_split.claim_order(7, 1, 2) == [3, 4, 5, 6, 0, 1, 2]
    assert warmup_split.claim_order(7, 2, 3) == [4, 5, 6, 0, 1, 2, 3]
    assert warmup_split.claim_order(3, 0, 1) == [0, 1, 2]


def test_a_step_claimed_by_another_process_is_skipped(tmp_path):
    ran = []
    steps = [(name, lambda name=name: ran.append(name)) for name in ("field", "tracker", "optimiser", "guard")]
    (tmp_path / "02-optimiser").touch()  # the other process has it
    assert warmup_split.run_steps(steps, 1, 2, tmp_path) == ["guard", "field", "tracker"]
    assert ran == ["guard", "field", "tracker"]
    # A second process finds every step claimed and runs none.
    assert warmup_split.run_steps(steps, 0, 2, tmp_path) == [] and len(ran) == 3


def test_the_demo_planner_offers_its_warm_up_as_named_steps():
    names = [name for name, _ in warmup_split._demo_steps("point-mass")]  # private on purpose: the children's planner
    assert names == ["field", "tracker", "flow-ahead", "surrogates", "optimiser", "guard", "guard-beside"]


def test_a_failing_compile_process_raises_with_its_error():
    with pytest.raises(
        RuntimeError,
        match=r"a compile process failed: .*ScenarioError: .*demo\.toml: uav\.model: unknown model \"no-such-model\"",
    ):
        warmup_split.split_compile(2, model="no-such-model", timeout_s=300)


def test_the_command_reports_a_failed_compile_process_and_exits_1(monkeypatch, capsys):
    from flowtrack.sim.tools.cli import main

    def failing(jobs, model=None):
        raise RuntimeError("flowtrack warmup: a compile process failed: MemoryError")

    monkeypatch.setattr(warmup_split, "split_compile", failing)
    assert main(["warmup", "--jobs", "2", "--model", "point-mass"]) == 1
    assert capsys.readouterr().err == "flowtrack warmup: a compile process failed: MemoryError\n"
