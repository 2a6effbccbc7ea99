"""python -m flowtrack.sim.tools.bounds: the rule with known answers, and the rewrite of a file's bounds."""

from __future__ import annotations

from conftest import ROOT
from test_verdicts import row, write_batch

from flowtrack.sim.tools.bounds import main, propose, rewrite, rule, targets

DEMO = ROOT / "scenarios" / "demo.toml"


def test_the_rule_is_the_worst_seed_plus_ten_percent_rounded_outward():
    assert rule("standoff_error_rms_m", 20.0) == 22.0
    assert rule("standoff_error_rms_m", 20.01) == 22.1  # 22.011 rounds up
    assert rule("height_error_rms_m", 0.33) == 0.4  # 0.363 rounds up
    assert rule("min_clearance_m", 15.75) == 14.1  # 14.175 rounds down
    assert rule("min_clearance_m", -5.0) == -5.5  # outward below zero too


def test_targets_are_the_own_models_and_point_mass_tables():
    got = {(t, m, k) for t, m, k, _ in targets(DEMO)}
    assert ("expect", "aerosonde", "min_clearance_m") in got
    assert ("expect.point-mass", "point-mass", "height_error_rms_m") in got
    assert not any(k == "collisions" for _, _, k in got)  # a requirement, not a statistic


def test_bounds_from_a_batch_and_the_rewrite(tmp_path, capsys):
    scen = tmp_path / "s.toml"
    scen.write_text(
        'format = 1\nname = "s"\n[uav]\nmodel = "point-mass"\n\n[expect]\n# a comment stays\n'
        "collisions = 0\nmin_clearance_m = 5.0  # why\nstandoff_error_rms_m = 90.0\n"
    )
    batch = write_batch(
        tmp_path / "b", [row(i, min_clearance_m=30.0 + i, standoff_error_rms_m=10.0 + i) for i in range(20)]
    )
    (b_clear, b_sto) = propose(
        [scen], {"point-mass": [row(i, min_clearance_m=30.0 + i, standoff_error_rms_m=10.0 + i) for i in range(20)]}
    )
    assert (b_clear.worst, b_clear.new, b_sto.worst, b_sto.new) == (30.0, 27.0, 29.0, 31.9)
    assert main([str(scen), "--seeds", "20", "--from", str(batch), "--write"]) == 0
    assert (
        "| s.toml | [expect] | point-mass | standoff_error_rms_m | 20 | 29.00 | 90 | 31.9 |  |"
        in capsys.readouterr().out
    )
    assert scen.read_text().endswith(
        "# a comment stays\ncollisions = 0\nmin_clearance_m = 27.0  # why\nstandoff_error_rms_m = 31.9\n"
    )
    assert rewrite(scen, [b_clear, b_sto]) == scen.read_text()  # again: the same file
