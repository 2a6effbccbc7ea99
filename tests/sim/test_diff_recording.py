"""flowtrack compare BASE NEW --record K: both flights of a regressed pair in one recording, read back."""

from __future__ import annotations

import numpy as np
import pytest
from rerun.chunk import RrdReader
from test_shrink import HEAD, TOWER

from flowtrack.sim.batch.rows import read_rows
from flowtrack.sim.recording.diff import BASE_COLOR, NEW_COLOR
from flowtrack.sim.recording.writer import TIMELINE
from flowtrack.sim.tools.cli import main


def test_the_recording_holds_both_traces_the_obstacle_the_target_and_both_runs_plots(tmp_path, capsys):
    src = tmp_path / "tower.toml"
    src.write_text(
        HEAD.format(duration_s=32.0, turn_guard="true").replace('name = "planted"', 'name = "tower"') + TOWER
    )
    common = ["--workers", "0", "--no-progress"]
    assert main(["batch", str(src), "--out", str(tmp_path / "base"), *common]) == 0
    assert main(["batch", str(src), "--set", "planner.turn_guard=false", "--out", str(tmp_path / "new"), *common]) == 1
    capsys.readouterr()
    code = main(
        ["compare", str(tmp_path / "base"), str(tmp_path / "new"), "--record", "3", "--out", str(tmp_path / "c")]
    )
    assert code == 1  # the gate fails: a new collision
    files = sorted((tmp_path / "c" / "recordings").glob("*.rrd"))
    assert [f.name for f in files] == ["01-tower-seed5-point-mass.rrd"]  # one pair, one regressed
    assert f"view it with: flowtrack view {files[0]}" in capsys.readouterr().out

    by_entity: dict[str, list] = {}
    for chunk in RrdReader(files[0]).stream():
        by_entity.setdefault(chunk.entity_path, []).append(chunk)

    def positions(entity: str) -> np.ndarray:
        out = []
        for c in by_entity[entity]:
            if c.is_static:
                continue
            rb = c.to_record_batch()
            col = next(n for n in rb.schema.names if n.endswith("Points3D:positions"))
            out += [np.asarray(v, float).reshape(-1, 3) for v in rb.column(col).to_pylist() if v]
        return np.vstack(out)

    base, new = positions("/world/base/uav"), positions("/world/new/uav")
    assert len(base) == len(new) > 100  # 32 s at 20 Hz each, on one timeline
    # The traces part where the base turns away from the tower and the new flies on into it.
    gap = np.linalg.norm(base - new, axis=1)
    assert gap[0] < 1e-6 and gap.max() > 20.0
    for entity in (
        "/world/base/trace",
        "/world/new/trace",
        "/world/base/trace/flown",
        "/world/new/trace/flown",
        "/world/obstacles/tower/shape",
        "/world/target",
        "/plots/clearance_m/base",
        "/plots/clearance_m/new",
        "/plots/standoff_error_m/base",
        "/plots/standoff_error_m/new",
        "/events",
    ):
        assert entity in by_entity, entity
    assert all(TIMELINE in c.timeline_names for c in by_entity["/world/new/uav"] if not c.is_static)

    def colors(entity: str) -> set[int]:
        out = set()
        for c in by_entity[entity]:
            rb = c.to_record_batch()
            for n in rb.schema.names:
                if n.endswith(":colors"):
                    out |= {int(v) for cell in rb.column(n).to_pylist() if cell for v in cell}
        return out

    # The base flight in one colour, the new one in another: the point, the flown trace and the plots.
    rgba = lambda c: (c[0] << 24) | (c[1] << 16) | (c[2] << 8) | 255
    for side, color in (("base", BASE_COLOR), ("new", NEW_COLOR)):
        for entity in (f"/world/{side}/uav", f"/world/{side}/trace/flown", f"/plots/clearance_m/{side}"):
            assert colors(entity) == {rgba(color)}, (entity, colors(entity))
    assert BASE_COLOR != NEW_COLOR

    # The new flight's clearance plot goes below zero, the base one's does not.
    def lowest(entity: str) -> float:
        values = []
        for c in by_entity[entity]:
            if not c.is_static:
                rb = c.to_record_batch()
                col = next(n for n in rb.schema.names if n.endswith("Scalars:scalars"))
                values += [float(np.min(v)) for v in rb.column(col).to_pylist() if v]
        return min(values)

    new_row = read_rows(tmp_path / "new" / "results.csv")[0]
    assert lowest("/plots/clearance_m/new") < 0.0 < lowest("/plots/clearance_m/base")
    assert lowest("/plots/clearance_m/new") == pytest.approx(new_row.min_clearance_m, abs=1e-3)
    texts = [
        t
        for c in by_entity["/events"]
        for t in c.to_record_batch()
        .column(next(n for n in c.to_record_batch().schema.names if n.endswith("TextLog:text")))
        .to_pylist()
    ]
    flat = [s for t in texts for s in (t if isinstance(t, list) else [t])]
    assert any("[new] enters an obstacle (collision)" in s for s in flat)
    assert any(s.startswith("tower seed 5 [point-mass]: collisions 0 -> 1") for s in flat)
    assert not any("flown again gives" in s for s in flat)  # both sides reproduce their batch rows


def test_record_below_one_is_exit_2(tmp_path, capsys):
    src = tmp_path / "tower.toml"
    src.write_text(HEAD.format(duration_s=4.0, turn_guard="true").replace('name = "planted"', 'name = "tower"') + TOWER)
    assert main(["batch", str(src), "--out", str(tmp_path / "b"), "--workers", "0", "--no-progress"]) in (0, 1)
    capsys.readouterr()
    assert (
        main(["compare", str(tmp_path / "b"), str(tmp_path / "b"), "--record", "0", "--out", str(tmp_path / "c")]) == 2
    )
    assert capsys.readouterr().err == "flowtrack compare: error: --record must be >= 1, got 0\n"


def _row(index: int, clearance: float, standoff: float = 10.0, collisions: int = 0, completed: bool = True):
    from flowtrack.sim.batch.rows import ResultRow
    from flowtrack.sim.run.results import Termination

    return ResultRow(
        index=index,
        run_id=f"r{index}",
        scenario=f"s{index}",
        scenario_path="s.toml",
        seed_index=0,
        seed=index,
        model="point-mass",
        passed=collisions == 0 and completed,
        termination=Termination.COMPLETED if completed else Termination.STALL,
        collisions=collisions,
        min_clearance_m=clearance,
        standoff_error_rms_m=standoff,
    )


def test_record_k_takes_the_k_worst_regressed_pairs_in_compares_order():
    """New collisions first (most clearance lost first), then a run that no longer completes, then
    clearance lost beyond 1 m, then standoff RMS risen beyond 5 %; pairs within those tolerances are
    not regressions and are never recorded."""
    from types import SimpleNamespace

    from flowtrack.sim.batch.compare import Pair
    from flowtrack.sim.search.diff_flights import worst_pairs

    pairs = {
        "within": Pair(_row(0, 20.0), _row(0, 19.5, standoff=10.4)),  # 0.5 m lost, 4 % rise: no regression
        "better": Pair(_row(1, 20.0), _row(1, 30.0, standoff=5.0)),
        "collide_small": Pair(_row(2, 12.0), _row(2, -1.0, collisions=1)),
        "stalls": Pair(_row(3, 20.0), _row(3, 20.0, completed=False)),
        "lost5": Pair(_row(4, 30.0), _row(4, 25.0)),
        "collide_big": Pair(_row(5, 40.0), _row(5, -8.0, collisions=2)),
        "standoff": Pair(_row(6, 30.0, standoff=10.0), _row(6, 30.0, standoff=11.0)),
        "lost12": Pair(_row(7, 30.0), _row(7, 18.0)),
        "both_collide": Pair(_row(8, -2.0, collisions=1), _row(8, -9.0, collisions=1)),  # lost 7 m, no new collision
    }
    comparison = SimpleNamespace(scenarios=[SimpleNamespace(pair_rows=tuple(pairs.values()))])
    name = {id(p): k for k, p in pairs.items()}
    order = [name[id(p)] for p in worst_pairs(comparison, 20)]
    assert order == ["collide_big", "collide_small", "stalls", "lost12", "both_collide", "lost5", "standoff"]
    assert [name[id(p)] for p in worst_pairs(comparison, 2)] == ["collide_big", "collide_small"]
