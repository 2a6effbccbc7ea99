"""The pytest plugin's summary against a baseline batch (``pytest scenarios/ --flowtrack-baseline DIR``).

Every scenario item's flight becomes a results row (the same row ``flowtrack batch`` writes); at
the end of the session the rows are paired with DIR's rows by scenario, model and seed and judged
as ``flowtrack compare`` judges them (flowtrack.sim.batch.verdicts: regressed, improved,
equivalent, inconclusive with why and the pairs it would need, unchanged, unpaired).  The summary
prints the verdicts, and the session fails (exit 1) when compare's gate fails.  Rows travel from
pytest-xdist workers to the controller in the test reports' ``user_properties``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import pytest

ROW_PROPERTY = "flowtrack_row"
_ROWS_KEY = pytest.StashKey[list]()
_RESULT_KEY = pytest.StashKey[Any]()


def row_cells(item: Any, name: str, result: Any) -> dict[str, str]:
    """The results row of one item's flight (scenario ``name``), as the cells of results.csv."""
    from flowtrack.sim.batch.engines import execute
    from flowtrack.sim.batch.plan import RunSpec, make_run_id

    spec = RunSpec(
        index=0,
        run_id=make_run_id(name, item.seed, (), item.model_name),
        scenario_path=str(item.path),
        scenario_name=name,
        seed_index=0,
        seed=item.seed,
        model=item.model,
        model_name=item.model_name,
        overrides=(),
        grid=(),
    )
    return execute(spec, runner=lambda *_: result).row.to_cells()


def collect(config: pytest.Config, report: pytest.TestReport) -> None:
    """Keep the row an item's report carries (on the controller, or without xdist)."""
    if report.when != "call":
        return
    for name, value in report.user_properties:
        if name == ROW_PROPERTY:
            config.stash.setdefault(_ROWS_KEY, []).append(value)


def judge_session(session: pytest.Session, baseline: str) -> None:
    """Pair the session's rows with the baseline batch; a failed gate fails the session."""
    from flowtrack.sim.batch.compare import CompareError, compare_rows, read_batch
    from flowtrack.sim.batch.rows import ResultRow, ResultsError

    cells = session.config.stash.get(_ROWS_KEY, [])
    if not cells or getattr(session.config, "workerinput", None) is not None:
        return
    rows = [dataclasses.replace(ResultRow.from_cells(c, source="pytest session"), index=i) for i, c in enumerate(cells)]
    try:
        base, note = read_batch(Path(baseline))
        # The session flies only its items: base runs it did not fly are no news, so they are dropped.
        flown = {(r.scenario, r.model, r.seed) for r in rows}
        base = [r for r in base if (r.scenario, r.model, r.seed) in flown]
        c = compare_rows(base, rows, baseline, "this session", notes=(note,) if note else ())
    except (CompareError, ResultsError) as exc:
        session.config.stash[_RESULT_KEY] = f"flowtrack: --flowtrack-baseline: {exc}"
        session.exitstatus = pytest.ExitCode.USAGE_ERROR
        return
    session.config.stash[_RESULT_KEY] = c
    if not c.passed and session.exitstatus == pytest.ExitCode.OK:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def summary(terminalreporter: Any, config: pytest.Config) -> None:
    from flowtrack.sim.batch.compare_output import text_summary

    c = config.stash.get(_RESULT_KEY, None)
    if c is None:
        return
    terminalreporter.section("flowtrack verdicts against the baseline")
    terminalreporter.write_line(c if isinstance(c, str) else f"base {c.base_dir}:\n{text_summary(c)}")
