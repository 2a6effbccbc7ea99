"""A pytest plugin: scenario TOML files as regression tests (entry point ``pytest11: flowtrack``).

Every scenario file becomes one test item per model and seed; an item flies the scenario headless
and fails when the run does not complete or misses an ``[expect]`` bound.  The failure lists every
failed bound (metric, bound, value) and the ``flowtrack run`` command that reproduces the run.

Which files
-----------
The plugin collects ``.toml`` files only when asked:

- paths given on the command line (``pytest scenarios/``, ``pytest my.toml``): every ``.toml``
  file in them that is a flowtrack scenario (a table with ``format`` and ``[uav]``; other TOML
  files, such as ``pyproject.toml``, are left alone);
- or, when pytest runs without paths (``testpaths`` or the current directory), the files and
  folders of the ini option ``flowtrack_scenarios`` (``flowtrack_scenarios = scenarios``).

A scenario file that the loader rejects is a collection error carrying the loader's one-line
message (file, key, problem).

Options
-------
``--flowtrack-seeds N``: seeds per scenario and model (default 1).  Seed 0 is the file's own
``seed``, seed k the batch's ``derive_seed(seed, k)`` (``flowtrack batch --seeds N`` flies the
same seeds).  ``--flowtrack-models a,b``: fly these ``uav.model`` values instead of each file's
own.  ``--flowtrack-repeat N`` flies each item with N seeds drawn from its seed and judges each
bound by its pass rate's Wilson interval against ``--flowtrack-pass-rate`` (an item whose interval
straddles it is reported FLAKY; flowtrack.sim.search.flaky).  Items carry the marker
``flowtrack_scenario`` (``-m "not flowtrack_scenario"`` skips them).
The plugin works under pytest-xdist: the controller decides which paths were asked for and passes
them to the workers.
"""

from __future__ import annotations

import os
import shlex
import tomllib
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import pytest

INI_OPTION = "flowtrack_scenarios"
MARKER = "flowtrack_scenario"
#: Key under which the controller hands the asked-for paths to pytest-xdist workers.
_WORKERINPUT_KEY = "flowtrack_scenario_roots"
_ROOTS_KEY = pytest.StashKey[tuple[Path, ...]]()
#: The session's config, for the report hook (it gets no config argument).
_CONFIG: dict[str, pytest.Config] = {}


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("flowtrack", "flowtrack scenario regression tests")
    group.addoption(
        "--flowtrack-seeds",
        type=int,
        default=1,
        metavar="N",
        help="seeds per scenario and model (default 1: the file's own seed)",
    )
    group.addoption(
        "--flowtrack-models",
        default=None,
        metavar="M1,M2",
        help="fly these uav.model values instead of each scenario's own",
    )
    group.addoption(
        "--flowtrack-baseline",
        default=None,
        metavar="BATCH_DIR",
        help="pair each flight with this batch's run (scenario, model, seed) and print flowtrack "
        "compare's verdicts in the summary; the session fails when compare's gate fails",
    )
    from flowtrack.sim.search.flaky import DEFAULT_PASS_RATE

    group.addoption(
        "--flowtrack-repeat",
        type=int,
        default=1,
        metavar="N",
        help="fly each item with N seeds from its seed; an item whose pass-rate interval (Wilson 95 %%) "
        "straddles --flowtrack-pass-rate is reported FLAKY",
    )
    group.addoption(
        "--flowtrack-pass-rate",
        type=float,
        default=DEFAULT_PASS_RATE,
        metavar="P",
        help=f"with --flowtrack-repeat: the pass rate a bound must show (default {DEFAULT_PASS_RATE:g})",
    )
    parser.addini(
        INI_OPTION, type="paths", default=[], help="scenario files or folders collected when pytest runs without paths"
    )


def _given_paths(config: pytest.Config) -> list[Path]:
    base = config.invocation_params.dir
    out = []
    for arg in config.args:
        text = str(arg).split("::", 1)[0]
        if text and not text.startswith("-"):
            out.append((base / text).resolve())
    return out


def _asked_roots(config: pytest.Config) -> tuple[Path, ...]:
    workerinput = getattr(config, "workerinput", None)
    if workerinput is not None and _WORKERINPUT_KEY in workerinput:
        return tuple(Path(p) for p in workerinput[_WORKERINPUT_KEY])
    if config.args_source is pytest.Config.ArgsSource.ARGS:
        return tuple(_given_paths(config))
    return tuple(Path(p).resolve() for p in config.getini(INI_OPTION))


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", f"{MARKER}: a flowtrack scenario flown as a regression test")
    _CONFIG["config"] = config
    if config.getoption("flowtrack_seeds") < 1:
        raise pytest.UsageError("--flowtrack-seeds must be >= 1")
    if config.getoption("flowtrack_repeat") < 1:
        raise pytest.UsageError("--flowtrack-repeat must be >= 1")
    if config.getoption("flowtrack_repeat") > 1:
        from flowtrack.sim.search.flaky import FlakyReport

        config.pluginmanager.register(FlakyReport(), "flowtrack-flaky")
    roots = _asked_roots(config)
    config.stash[_ROOTS_KEY] = roots
    if getattr(config, "workerinput", None) is None and config.args_source is not pytest.Config.ArgsSource.ARGS:
        # No paths given: collect the ini option's scenarios beside testpaths.  Only roots not
        # already collected are added, so a folder is never collected twice.
        given = _given_paths(config)
        extra = [str(r) for r in roots if not any(r == g or g in r.parents for g in given)]
        config.args = [*config.args, *extra]


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node: Any) -> None:
    """pytest-xdist: the workers get explicit paths, so tell them what the controller was asked."""
    node.workerinput[_WORKERINPUT_KEY] = [str(p) for p in node.config.stash[_ROOTS_KEY]]


def _is_asked(path: Path, roots: Sequence[Path]) -> bool:
    path = path.resolve()
    return any(path == r or r in path.parents for r in roots)


def pytest_collect_file(file_path: Path, parent: pytest.Collector) -> pytest.Collector | None:
    if file_path.suffix != ".toml" or not _is_asked(file_path, parent.config.stash[_ROOTS_KEY]):
        return None
    if not looks_like_scenario(file_path):
        return None
    return ScenarioFile.from_parent(parent, path=file_path)


def looks_like_scenario(path: Path) -> bool:
    """A TOML table with ``format`` and a ``[uav]`` table; a file that is not valid TOML counts too,
    so that a broken scenario is reported (by the loader) instead of silently not collected."""
    try:
        raw = tomllib.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError:
        return False
    except tomllib.TOMLDecodeError:
        return True
    return "format" in raw and isinstance(raw.get("uav"), dict)


def _models(config: pytest.Config) -> list[str | None]:
    text = config.getoption("flowtrack_models")
    if not text:
        return [None]
    models = [m.strip() for m in text.split(",") if m.strip()]
    if not models:
        raise pytest.UsageError(f"--flowtrack-models {text!r}: no model named")
    return models


def rerun_command(path: Path, seed: int, model: str | None, cwd: Path) -> str:
    """``flowtrack run FILE --seed S [--model M]``, with FILE relative to ``cwd`` when it lies below it."""
    try:
        shown = str(path.resolve().relative_to(cwd.resolve()))
    except ValueError:
        shown = str(path.resolve())
    args = ["flowtrack", "run", shown, "--seed", str(seed)]
    if model is not None:
        args += ["--model", model]
    return " ".join(shlex.quote(a) for a in args)


class ScenarioFile(pytest.File):
    """One scenario file: an item per model (``--flowtrack-models``) and seed (``--flowtrack-seeds``)."""

    def collect(self) -> Iterator[ScenarioItem]:
        from flowtrack.sim.batch.plan import derive_seed
        from flowtrack.sim.scenario.loader import load_scenario
        from flowtrack.sim.scenario.spec import ScenarioError

        seeds = self.config.getoption("flowtrack_seeds")
        for model in _models(self.config):
            try:
                # Every model is validated here, so that a bad file or model is a collection error.
                scenario = load_scenario(self.path, model=model)
            except ScenarioError as exc:
                raise self.CollectError(exc.message) from None
            for k in range(seeds):
                seed = derive_seed(scenario.seed, k)
                name = f"{scenario.name}[{scenario.uav.model}-seed={seed}]"
                item = ScenarioItem.from_parent(self, name=name, model=model, seed=seed, model_name=scenario.uav.model)
                item.add_marker(MARKER)
                yield item


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    config = _CONFIG.get("config")
    if config is not None and config.getoption("flowtrack_baseline"):
        from flowtrack.sim.tools.plugin_baseline import collect

        collect(config, report)


def pytest_sessionfinish(session: pytest.Session) -> None:
    if session.config.getoption("flowtrack_baseline"):
        from flowtrack.sim.tools.plugin_baseline import judge_session

        judge_session(session, session.config.getoption("flowtrack_baseline"))


def pytest_terminal_summary(terminalreporter, config: pytest.Config) -> None:
    if config.getoption("flowtrack_baseline"):
        from flowtrack.sim.tools.plugin_baseline import summary

        summary(terminalreporter, config)


class ScenarioRunFailed(Exception):
    """A scenario run that did not complete or missed a bound; the message is the report."""


class ScenarioItem(pytest.Item):
    """One flight of a scenario file with one model and one seed."""

    def __init__(self, *, model: str | None, seed: int, model_name: str, **kwargs) -> None:
        super().__init__(**kwargs)
        self.model = model
        self.seed = seed
        self.model_name = model_name

    def runtest(self) -> None:
        from flowtrack.sim.run.loop import run_scenario
        from flowtrack.sim.run.results import Termination
        from flowtrack.sim.scenario.loader import load_scenario

        repeat = self.config.getoption("flowtrack_repeat")
        if repeat > 1:  # flakiness: each bound's pass rate over the seeds (flowtrack.sim.search.flaky)
            from flowtrack.sim.search.flaky import repeated_problems

            problem = repeated_problems(self, repeat, self.config.getoption("flowtrack_pass_rate"))
            if problem is not None:
                raise ScenarioRunFailed(problem[1])
            return
        scenario = load_scenario(self.path, model=self.model, seed=self.seed)
        result = run_scenario(scenario)
        if self.config.getoption("flowtrack_baseline"):  # the summary's verdicts (flowtrack.sim.tools.plugin_baseline)
            from flowtrack.sim.tools.plugin_baseline import ROW_PROPERTY, row_cells

            self.user_properties.append((ROW_PROPERTY, row_cells(self, scenario.name, result)))
        problems = []
        if result.termination is not Termination.COMPLETED:
            problems.append(f"run ended {result.termination.value}: {result.termination_message}")
        if not result.expectations:
            problems.append("the scenario has no [expect] bounds, so it tests nothing")
        failed = [e for e in result.expectations if not e.passed]
        problems += [e.describe() for e in failed]
        if problems:
            head = (
                f"{self.path.name} [{result.model}, seed {self.seed}]: "
                f"{len(failed)} of {len(result.expectations)} bounds failed"
            )
            lines = [
                head,
                *(f"  {p}" for p in problems),
                f"re-run: {rerun_command(self.path, self.seed, self.model, self.config.invocation_params.dir)}",
            ]
            raise ScenarioRunFailed("\n".join(lines))

    # Returns what pytest.Item.repr_failure does: a str, or a TerminalRepr (pytest's private _pytest module).
    def repr_failure(self, excinfo: pytest.ExceptionInfo[BaseException], style=None):
        if isinstance(excinfo.value, ScenarioRunFailed):
            return str(excinfo.value)
        return super().repr_failure(excinfo, style=style)

    def reportinfo(self) -> tuple[os.PathLike[str] | str, int | None, str]:
        return self.path, None, f"{self.path.name} [{self.model_name}, seed {self.seed}]"
