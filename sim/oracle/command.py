"""``flowtrack oracle``: the oracle of one scenario, the planner's score table, and a cached
``oracle_standoff_rms`` for other tools (ablation and report columns).

    flowtrack oracle SCENARIO [--seed N] [--out DIR] [--json] [--no-rrd]
    flowtrack oracle --table DIR [--seed N]

casadi is imported only when a command runs (through sim.oracle.core).
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from flowtrack.sim.scenario.spec import POINT_MASS

if TYPE_CHECKING:
    from flowtrack.sim.run.results import RunResult

ORACLE_VERSION = 1  # bump when the oracle's result may change: invalidates the cache
DEFAULT_CACHE = Path("runs") / "oracle-cache.json"
EXIT_OK, EXIT_FAILED = 0, 1


class OracleFailed(RuntimeError):
    """No candidate path passed the independent replay check: there is no bound."""


@dataclass(frozen=True, slots=True)
class ScoreRow:
    """Settled standoff error RMS (m) of one scenario: planner fixed, optimised, the oracle."""

    scenario: str
    fixed_m: float
    optimised_m: float
    oracle_m: float
    oracle_solve_s: float

    @property
    def fixed_ratio(self) -> float:
        return self.fixed_m / self.oracle_m if self.oracle_m > 0 else math.inf

    @property
    def optimised_ratio(self) -> float:
        return self.optimised_m / self.oracle_m if self.oracle_m > 0 else math.inf


def _load(path: Path, seed: int | None, optimize: bool | None = None):
    from flowtrack.sim.scenario.loader import load_scenario

    overrides = {} if optimize is None else {"planner.optimize": optimize}
    return load_scenario(path, overrides=overrides, model=POINT_MASS, seed=seed)


@functools.cache
def code_digest() -> str:
    """A digest of every source file of flowtrack's planner and simulator: the oracle starts
    from a flight of the planner, so a cached result belongs to the code that made it."""
    root = Path(__file__).resolve().parents[2]
    h = hashlib.sha256()
    for sub in ("planner", "sim"):
        for f in sorted((root / sub).rglob("*.py")):
            h.update(str(f.relative_to(root)).encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _cache_key(path: Path, seed: int | None) -> str:
    digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]
    return f"v{ORACLE_VERSION}:{Path(path).name}:{digest}:seed={seed}:code={code_digest()}"


def _read_cache(cache, key: str) -> dict | None:
    if cache is None or not Path(cache).is_file():
        return None
    return json.loads(Path(cache).read_text()).get(key)


def _write_cache(cache, key: str, res) -> None:
    if cache is None:
        return
    store = json.loads(Path(cache).read_text()) if Path(cache).is_file() else {}
    store[key] = {"oracle_m": res.run.metrics.standoff_error_rms_m, "solve_s": res.solve_s, "best": res.best}
    Path(cache).parent.mkdir(parents=True, exist_ok=True)
    Path(cache).write_text(json.dumps(store, indent=1) + "\n")


def oracle_standoff_rms(
    scenario_path: str | Path, seed: int | None = None, cache: str | Path | None = DEFAULT_CACHE
) -> float:
    """The oracle's settled standoff error RMS (m) of a scenario flown point-mass.

    Results are cached in the JSON file ``cache`` (None: no cache) under the scenario file's
    content hash, the seed, ORACLE_VERSION and :func:`code_digest` (``flowtrack oracle
    SCENARIO`` fills it too).
    Raises :class:`OracleFailed` when no path passes the replay check.
    """
    path = Path(scenario_path)
    hit = _read_cache(cache, _cache_key(path, seed))
    if hit is not None:
        return float(hit["oracle_m"])
    from flowtrack.sim.oracle.core import solve_oracle

    res = solve_oracle(_load(path, seed))
    if res.run is None:
        raise OracleFailed(f"{path}: no oracle path passed the replay check")
    _write_cache(cache, _cache_key(path, seed), res)
    return float(_settled_rms(res.run, path, "oracle"))


def _settled_rms(run: RunResult, path: Path, who: str) -> float:
    """The run's settled standoff error RMS; a run with no settled sample has none to score."""
    value = run.metrics.standoff_error_rms_m
    if value is None:
        raise OracleFailed(f"{path}: the {who} run has no settled samples (no standoff error RMS)")
    return value


def planner_score(
    scenario_path: str | Path, seed: int | None = None, cache: str | Path | None = DEFAULT_CACHE
) -> ScoreRow:
    """Fixed and optimised planner against the oracle on one scenario (point-mass, one seed).

    The oracle starts from the run of the scenario as configured (its ``planner.optimize``),
    as ``flowtrack oracle SCENARIO`` does; a cached oracle result is used when there is one.
    """
    from flowtrack.sim.oracle.core import solve_oracle
    from flowtrack.sim.run.loop import run_scenario

    path = Path(scenario_path)
    runs = {opt: run_scenario(_load(path, seed, opt)) for opt in (False, True)}
    scenario = _load(path, seed)
    hit = _read_cache(cache, _cache_key(path, seed))
    if hit is None:
        res = solve_oracle(scenario, flown=runs[scenario.planner.optimiser.enabled])
        if res.run is None:
            raise OracleFailed(f"{path}: no oracle path passed the replay check")
        _write_cache(cache, _cache_key(path, seed), res)
        hit = {"oracle_m": res.run.metrics.standoff_error_rms_m, "solve_s": res.solve_s}
    return ScoreRow(
        scenario.name,
        _settled_rms(runs[False], path, "fixed planner's"),
        _settled_rms(runs[True], path, "optimised planner's"),
        float(hit["oracle_m"]),
        float(hit["solve_s"]),
    )


def _ratio(value: float) -> str:
    # An oracle error of millimetres (no conflict with the circle) makes the ratio meaningless.
    return "> 1000" if value > 1000.0 else f"{value:.1f}"


def score_table(rows: list[ScoreRow]) -> str:
    """The Markdown table of :func:`planner_score` rows."""
    lines = [
        "| scenario | fixed (m) | optimised (m) | oracle (m) | fixed ÷ oracle | optimised ÷ oracle | oracle solve (s) |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r.scenario} | {r.fixed_m:.1f} | {r.optimised_m:.1f} | {r.oracle_m:.3g} | "
            f"{_ratio(r.fixed_ratio)} | {_ratio(r.optimised_ratio)} | {r.oracle_solve_s:.0f} |"
        )
    return "\n".join(lines)


def _finite(value):
    """JSON-safe: non-finite floats become null (as in metrics.json)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def _summary(res) -> dict:
    return _finite(
        {
            "kind": "oracle",
            "solve_s": res.solve_s,
            "best_start": res.best,
            "max_node_gap_m": res.max_node_gap_m,
            "flown_standoff_error_rms_m": res.flown.metrics.standoff_error_rms_m,
            "candidates": [
                {
                    **{k: v for k, v in asdict(c).items() if k != "check"},
                    "replay_passed": c.check.passed,
                    "replay": asdict(c.check),
                }
                for c in res.candidates
            ],
        }
    )


def cmd_oracle(args) -> int:
    from flowtrack.sim.oracle.core import solve_oracle
    from flowtrack.sim.run.outputs import write_outputs
    from flowtrack.sim.scenario.loader import obstacle_scenarios

    if args.table:
        rows = [planner_score(p, args.seed) for p in obstacle_scenarios(Path(args.table))]
        print(score_table(rows))
        return EXIT_OK
    if not args.scenario:
        print("flowtrack oracle: error: give a SCENARIO or --table DIR", file=sys.stderr)
        return 2
    from flowtrack.sim.scenario.paths import resolve_scenario

    path = resolve_scenario(args.scenario)
    scenario = _load(path, args.seed)
    res = solve_oracle(scenario)
    summary = _summary(res)
    out_dir = Path(args.out) if args.out else Path("runs") / f"{scenario.name}-oracle"
    if res.run is None:
        print(
            json.dumps(summary, indent=2)
            if args.json
            else f"FAILED {scenario.name}: no candidate passed the replay check; no bound\n"
            + "\n".join(f"  {c.name}: {'; '.join(c.check.failures)}" for c in res.candidates)
        )
        return EXIT_FAILED
    write_outputs(res.run, out_dir)
    _write_cache(DEFAULT_CACHE, _cache_key(path, args.seed), res)
    payload = json.loads((out_dir / "metrics.json").read_text())
    payload.update(summary)
    (out_dir / "metrics.json").write_text(json.dumps(payload, indent=2) + "\n")
    if not args.no_rrd:
        from flowtrack.sim.recording.writer import write_recording

        write_recording(
            res.run,
            out_dir / "run.rrd",
            standoff_radius_m=scenario.planner.tracking.standoff_radius_m,
            standoff_height_m=scenario.planner.tracking.standoff_height_m,
            extra_traces={"flown": res.flown.vehicle.uav_position_m},
        )
    if args.json:
        print(json.dumps(payload, indent=2))
    else:
        m, f = res.run.metrics, res.flown.metrics
        print(
            f"oracle {scenario.name} [point-mass, seed {scenario.seed}]: best start {res.best}, "
            f"solve {res.solve_s:.1f} s, replay passed"
        )
        print(
            f"  settled standoff error RMS: oracle {m.standoff_error_rms_m:.3f} m, flown {f.standoff_error_rms_m:.3f} m"
        )
        print(
            f"  height error RMS: oracle {m.height_error_rms_m:.3f} m; min clearance "
            f"{'n/a' if m.min_clearance_m is None else f'{m.min_clearance_m:.2f} m'}"
        )
        for c in res.candidates:
            print(
                f"  start {c.name}: {c.status}, {c.iterations} iterations, {c.solve_s:.1f} s, "
                f"standoff RMS {c.standoff_rms_m if c.standoff_rms_m is None else round(c.standoff_rms_m, 3)} m, "
                f"replay {'ok' if c.check.passed else 'FAILED: ' + '; '.join(c.check.failures)}"
            )
        print(f"  wrote {out_dir / 'metrics.json'} and {out_dir / 'trajectory.csv'}")
    return EXIT_OK


def register_cli(subparsers) -> None:
    """Add ``oracle`` to an ``argparse`` subparsers object."""
    p = subparsers.add_parser(
        "oracle",
        help="clairvoyant best path of a scenario's point-mass UAV (an offline bound)",
        description="Solve for the best trajectory of the point-mass UAV with perfect knowledge of the "
        "target's and every obstacle's true motion (pop-ups included): a clairvoyant bound. "
        "The path is replayed at the vehicle tick and checked against the exact clearance and "
        "the limits; a path that fails is reported as failed, never as a bound.",
    )
    p.add_argument("scenario", nargs="?", help="scenario TOML, or the name of a bundled one")
    p.add_argument("--seed", type=int, help="override the scenario seed (of the flown start guess)")
    p.add_argument("--out", help="output folder (default: runs/<scenario name>-oracle/)")
    p.add_argument("--json", action="store_true", help="print metrics.json to stdout")
    p.add_argument("--no-rrd", action="store_true", help="do not write the Rerun recording")
    p.add_argument(
        "--table", metavar="DIR", help="print the planner-vs-oracle Markdown table of every obstacle scenario in DIR"
    )
    p.set_defaults(func=cmd_oracle)
