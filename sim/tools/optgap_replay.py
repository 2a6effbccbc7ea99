"""``flowtrack optgap --save FILE`` and ``flowtrack optgap --replay FILE``: the recorded full
optimisations of one optgap run, and the real-time search run again on them with other search
keys (docs/method.md §6.8).

    flowtrack optgap SCENARIO [...] --save FILE       # fly, solve offline, keep the problems
    flowtrack optgap --replay FILE [--set planner.KEY=VALUE ...] [--json] [--out CSV]

A replay does not fly: it runs the search (flowtrack.planner.optimize.replay) on every recorded
problem, from the recorded warm start and seed, and scores it against the recorded offline
best (lowered to the replay's cost where that is lower).  It takes seconds where a flight and
its offline solve take minutes, so a change to the search can be tried on many settings first;
because the flight is the recorded one, a setting's own flight must then be measured with
``flowtrack optgap`` (a better search also changes the warm starts and the path it flies).
Only the keys of flowtrack.planner.optimize.replay.SEARCH_KEYS may change.  The file is a
Python pickle: replay only files you wrote.
"""

from __future__ import annotations

import pickle
import time
from pathlib import Path

from flowtrack.sim.run.results import OutputError
from flowtrack.sim.scenario.spec import ScenarioError

FORMAT = "flowtrack-optgap-problems/1"


def write_problems(path: Path, scenario, overrides: dict, problems: list, gaps: list) -> None:
    """Write the run's recorded problems and their offline results to ``path``."""
    data = {
        "format": FORMAT,
        "scenario_path": str(scenario.path),
        "overrides": dict(overrides),
        "model": scenario.uav.model,
        "seed": scenario.seed,
        "planner": scenario.planner,
        "problems": problems,
        "gaps": gaps,
    }
    try:
        with open(path, "wb") as fh:
            pickle.dump(data, fh, protocol=pickle.HIGHEST_PROTOCOL)
    except OSError as exc:
        raise OutputError(f"--save {path}: cannot write: {exc.strerror or exc}") from None


def read_problems(path: Path) -> dict:
    """The contents of a ``--save`` file; ScenarioError naming ``--replay`` otherwise."""
    try:
        with open(path, "rb") as fh:
            data = pickle.load(fh)
    except FileNotFoundError:
        raise ScenarioError(f"--replay {path}: no such file") from None
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError) as exc:
        raise ScenarioError(f"--replay {path}: not a file written by optgap --save ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ScenarioError(f"--replay {path}: not a file written by optgap --save (format {FORMAT})")
    return data


def replay_config(data: dict, path: Path, new: dict):
    """The planner configuration of the replay: the recorded scenario with its recorded
    overrides and the ``new`` ones, checked by the scenario loader; ScenarioError if a new
    key is not a search key, or if the scenario file now gives another planner."""
    from flowtrack.planner.config import PLANNER_KEYS
    from flowtrack.planner.optimize.replay import SEARCH_KEYS
    from flowtrack.sim.scenario.loader import load_scenario

    for key in new:
        name = key.removeprefix("planner.")
        if not key.startswith("planner.") or name not in SEARCH_KEYS:
            raise ScenarioError(
                f"--set {key}: a replay runs the search again on the recorded problems; it may change "
                f"only the search keys ({', '.join('planner.' + k for k in SEARCH_KEYS)}); fly "
                "`flowtrack optgap` for any other key"
            )
    saved = data["planner"]
    overrides = {**data["overrides"], **new}
    scenario = load_scenario(data["scenario_path"], overrides=overrides, model=data["model"], seed=data["seed"])
    for name in PLANNER_KEYS:
        if name in SEARCH_KEYS:
            continue
        if scenario.planner.key_value(name) != saved.key_value(name):
            raise ScenarioError(
                f"--replay {path}: {data['scenario_path']} now gives planner.{name} = "
                f"{scenario.planner.key_value(name)!r}, not the recorded {saved.key_value(name)!r}"
            )
    return scenario.planner


def replay(data: dict, planner) -> dict:
    """The JSON object of a replay: the optgap summary of the replayed choices, the recorded
    run's share for comparison, and ``per_cycle`` the replayed CycleGap list."""
    from flowtrack.planner.optimize.gap_summary import summarize
    from flowtrack.planner.optimize.replay import replay_search, replayed_gap

    t0 = time.perf_counter()
    gaps = []
    for p, solved in zip(data["problems"], data["gaps"], strict=True):
        gaps.append(replayed_gap(p, solved, replay_search(p, planner.optimiser)))
    recorded = summarize(data["gaps"])
    head = {"scenario": Path(data["scenario_path"]).stem, "model": data["model"], "seed": data["seed"]}
    return {
        **head,
        **summarize(gaps).as_dict(),
        "recorded_share_attained_ge_0_9": recorded.share_attained_ge_0_9,
        "recorded_realtime_evaluations": recorded.realtime_evaluations,
        "run_wall_s": 0.0,
        "replay_wall_s": time.perf_counter() - t0,
        "note": "replay: the search run again on the recorded problems (not flown; realtime_evaluations "
        "counts the searches' rollouts only)",
        "per_cycle": gaps,
    }
