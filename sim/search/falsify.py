"""``flowtrack falsify FAMILY --budget N --seed S --objective min_clearance|standoff --out DIR``.

Search a generator family for the encounters that are worst for the planner: CMA-ES
(:mod:`.strategies`) over the family's own draws (:mod:`.space`), every candidate a fair
encounter by the family's rules.  Each generation of candidates is written as scenario files
(``DIR/candidates/<id>.toml``) and screened point-mass on the batch engine
(``DIR/screen/gNNNN/``: the process pool, or Dask with ``--dask``); the ``--confirm K`` worst
are flown again in 6-DOF (``DIR/confirm/``, the file's model unless ``--confirm-model``).

The objective is minimised: ``min_clearance`` is the run's ``min_clearance_m`` (distance to the
true surface, negative inside), ``standoff`` the settled tracking error turned to a maximum
(score ``-standoff_error_rms_m``).  A run without a value for the metric scores
:data:`MISSING_SCORE` (the search moves away from it; it is still a row).

Files: ``candidates.csv`` (a row per screened candidate, :mod:`.ledger`), ``falsify.json`` (the
request; ``--resume`` refuses another), ``cma-state.pkl``, ``worst/<id>.toml`` (the confirmed
worst, with the family's ``[expect]`` bounds and both fidelities' values in a comment),
``falsify.md`` and ``summary.json``.  An interrupted run resumes with ``--resume``: every
candidate already flown is kept, none is flown or counted twice.

Exit status: 0 no candidate failed its ``[expect]`` bounds; 1 one did (in either fidelity);
2 a usage error; 130 interrupted.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import signal
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from flowtrack.sim.batch.engines import run_batch, run_from_file
from flowtrack.sim.batch.plan import BatchError, plan_batch
from flowtrack.sim.batch.rows import MANIFEST_FILE, ResultRow
from flowtrack.sim.scenario.generate import FAMILIES
from flowtrack.sim.scenario.overrides import OverrideError, parse_override
from flowtrack.sim.scenario.spec import POINT_MASS, ScenarioError, one_line
from flowtrack.sim.scenario.toml_writer import to_toml
from flowtrack.sim.search.ledger import CandidateRow, Ledger, atomic_write
from flowtrack.sim.search.strategies import DEFAULT_SIGMA0, OBJECTIVES, SearchError, Setup, make_search

MISSING_SCORE = 1e6
DEFAULT_CONFIRM = 5
REQUEST_FILE = "falsify.json"


class FalsifyError(ValueError):
    """A bad request (the message is one line for the user)."""


@dataclass(frozen=True)
class Request:
    family: str
    budget: int
    seed: int
    objective: str
    out: Path
    search: str = "cma"
    popsize: int | None = None
    sigma0: float = DEFAULT_SIGMA0
    confirm: int = DEFAULT_CONFIRM
    screen_model: str = POINT_MASS
    confirm_model: str | None = None
    overrides: dict[str, Any] = field(default_factory=dict)
    workers: int | None = None
    dask: str | None = None
    #: flies one run (flowtrack.sim.batch.engines.Runner); None: the simulator.  Not part of the
    #: request's record: tests swap in a stand-in.
    runner: Any = None

    def manifest(self) -> dict:
        keep = (
            "family",
            "budget",
            "seed",
            "objective",
            "search",
            "popsize",
            "sigma0",
            "confirm",
            "screen_model",
            "confirm_model",
            "overrides",
        )
        return json.loads(json.dumps({"format": 1, **{k: v for k, v in asdict(self).items() if k in keep}}))


def check(req: Request) -> Request:
    """The request with its popsize filled in; a :class:`FalsifyError` for what cannot be searched."""
    if req.family not in FAMILIES:
        raise FalsifyError(f"unknown family {req.family!r}; `flowtrack generate --list` names them")
    if req.budget < 1:
        raise FalsifyError(f"--budget must be >= 1, got {req.budget}")
    if req.objective not in OBJECTIVES:
        raise FalsifyError(
            f"--objective {req.objective!r}: not a metric falsify can search; give one of {', '.join(OBJECTIVES)}"
        )
    if req.search not in ("cma", "random"):
        raise FalsifyError(f"--search {req.search!r}: give cma or random")
    if req.confirm < 0:
        raise FalsifyError(f"--confirm must be >= 0, got {req.confirm}")
    if req.popsize is not None and req.popsize < 2:
        raise FalsifyError(f"--popsize must be >= 2, got {req.popsize}")
    if not 0.0 < req.sigma0 <= 1.0:
        raise FalsifyError(f"--sigma0 must be in (0, 1] (a share of the unit cube), got {req.sigma0:g}")
    if req.workers is not None and req.workers < 0:
        raise FalsifyError(f"--workers must be >= 0, got {req.workers}")
    if req.popsize is None:
        from flowtrack.sim.search.space import dimension

        # cma's default population, 4 + floor(3 ln D).
        req = Request(**{**asdict(req), "popsize": 4 + int(3 * math.log(dimension(req.family)))})
    return req


def score_of(row: ResultRow, objective: str) -> float:
    metric, sign = OBJECTIVES[objective]
    v = row.value(metric)
    return sign * v if math.isfinite(v) else MISSING_SCORE


def _fly(files: list[Path], batch_dir: Path, model: str | None, req: Request) -> dict[str, ResultRow]:
    """Fly ``files`` as one batch in ``batch_dir`` (resumed when it was started): rows by scenario name."""
    plan = plan_batch([str(f) for f in files], models=[model])
    outcome = run_batch(
        plan,
        batch_dir,
        workers=req.workers,
        dask=req.dask,
        resume=(batch_dir / MANIFEST_FILE).is_file(),
        runner=req.runner or run_from_file,
        progress=False,
    )
    if outcome.interrupted:
        raise KeyboardInterrupt
    return {r.scenario: r for r in outcome.rows}


def _open(req: Request) -> None:
    path = req.out / REQUEST_FILE
    mine = req.manifest()
    if path.is_file():
        try:
            old = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise FalsifyError(f"{path}: not a falsify request ({one_line(str(exc))}); cannot resume") from None
        if old != mine:
            diff = sorted(k for k in set(old) | set(mine) if old.get(k) != mine.get(k))
            raise FalsifyError(
                f"{req.out}: holds another falsification (differs in: {', '.join(diff)}); use another --out"
            )
    else:
        req.out.mkdir(parents=True, exist_ok=True)
        atomic_write(path, json.dumps(mine, indent=2) + "\n")


@dataclass
class Outcome:
    req: Request
    ledger: Ledger
    confirmed: list[tuple[CandidateRow, ResultRow | None]]
    screen_rows: dict[str, ResultRow]

    @property
    def failed(self) -> bool:
        return any(not r.passed for r in self.screen_rows.values()) or any(
            c is not None and not c.passed for _, c in self.confirmed
        )


def falsify(req: Request, log=print) -> Outcome:
    """Run (or resume) the search of ``req``; see the module docstring."""
    req = check(req)
    _open(req)
    ledger = Ledger(req.out)
    assert req.popsize is not None, "check() fills in the popsize"
    setup = Setup(req.family, req.seed, req.budget, int(req.popsize), req.overrides, req.out)
    search = make_search(req.search, setup, req.sigma0)
    cand_dir = req.out / "candidates"
    cand_dir.mkdir(exist_ok=True)
    screen_rows: dict[str, ResultRow] = {}
    g = search.start(set(ledger.rows))
    while setup.size(g):
        cands = search.candidates(g)
        files = []
        for c in cands:
            f = cand_dir / f"{c.id}.toml"
            if not f.is_file():
                atomic_write(f, to_toml(c.raw))
            files.append(f)
        if any(c.id not in ledger for c in cands):
            rows = _fly(files, req.out / "screen" / f"g{g:04d}", req.screen_model, req)
            ledger.append([_row(c, rows[c.id], req, cand_dir) for c in cands])
        best = ledger.ranked()[0]
        log(
            f"generation {g}: {len(ledger)}/{req.budget} screened; worst so far {req.objective} "
            f"score {best.score:.3g} ({best.id})",
            file=sys.stderr,
        )
        search.tell(g, [ledger.rows[c.id].score for c in cands])
        g += 1
    worst = ledger.ranked()[: req.confirm]
    confirmed: list[tuple[CandidateRow, ResultRow | None]] = [(w, None) for w in worst]
    if worst:
        rows = _fly([Path(w.file) for w in worst], req.out / "confirm", req.confirm_model, req)
        confirmed = [(w, rows.get(w.id)) for w in worst]
    from flowtrack.sim.batch.rows import read_rows

    for d in sorted((req.out / "screen").glob("g*")):  # this process's generations and a resumed run's
        screen_rows.update({r.scenario: r for r in read_rows(d / "results.csv")})
    out = Outcome(req, ledger, confirmed, screen_rows)
    from flowtrack.sim.search.falsify_report import write_report

    write_report(out)
    return out


def _row(c, r: ResultRow, req: Request, cand_dir: Path) -> CandidateRow:
    return CandidateRow(
        c.eval,
        c.id,
        c.generation,
        req.search,
        str((cand_dir / f"{c.id}.toml").resolve()),
        c.draws,
        r.model,
        r.termination.value,
        r.collisions,
        r.min_clearance_m,
        r.standoff_error_rms_m,
        score_of(r, req.objective),
    )


# ----------------------------------------------------------------------------------------------
# Command line
# ----------------------------------------------------------------------------------------------
def _handler(args: argparse.Namespace) -> int:
    from flowtrack.sim.batch.process import sigterm_to_interrupt as _sigterm_to_interrupt
    from flowtrack.sim.search.falsify_report import text_summary

    try:
        overrides = dict(parse_override(s) for s in args.set or [])
        req = Request(
            args.family,
            args.budget,
            args.seed,
            args.objective,
            Path(args.out),
            args.search,
            args.popsize,
            args.sigma0,
            args.confirm,
            args.screen_model,
            args.confirm_model,
            overrides,
            args.workers,
            args.dask,
        )
        if args.resume and not (req.out / REQUEST_FILE).is_file():
            raise FalsifyError(f"{req.out}: nothing to resume (no {REQUEST_FILE})")
        if not args.resume and (req.out / REQUEST_FILE).is_file():
            raise FalsifyError(f"{req.out}: already holds a falsification; use --resume or another --out")
        previous = signal.signal(signal.SIGTERM, _sigterm_to_interrupt)
        try:
            out = falsify(req)
        finally:
            signal.signal(signal.SIGTERM, previous)
    except (FalsifyError, SearchError, OverrideError, BatchError) as exc:
        print(f"flowtrack falsify: error: {one_line(str(exc))}", file=sys.stderr)
        return 2
    except ScenarioError as exc:
        print(f"flowtrack falsify: error: {exc.message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            f"flowtrack falsify: stopped; continue with the same command and --resume (--out {shlex.quote(args.out)})",
            file=sys.stderr,
        )
        return 130
    print(text_summary(out))
    return 1 if out.failed else 0


def register_cli(subparsers) -> None:
    p = subparsers.add_parser(
        "falsify",
        help="search a family for the encounters worst for the planner (CMA-ES)",
        description="Search a generator family's parameters with CMA-ES for fair encounters "
        "that minimise the objective; screen point-mass, confirm the worst in 6-DOF.",
    )
    p.add_argument("family", help="a family of `flowtrack generate --list`")
    p.add_argument("--budget", type=int, required=True, help="candidates to screen (point-mass flights)")
    p.add_argument("--seed", type=int, default=0, help="search seed (default 0)")
    p.add_argument("--objective", default="min_clearance", help="min_clearance (default) or standoff")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--search", default="cma", help="cma (default) or random (the family's own draws: a baseline)")
    p.add_argument(
        "--confirm",
        type=int,
        default=DEFAULT_CONFIRM,
        metavar="K",
        help=f"fly the K worst again in 6-DOF (default {DEFAULT_CONFIRM}; 0: none)",
    )
    p.add_argument("--confirm-model", help="model of the confirmation (default: the file's, aerosonde)")
    p.add_argument("--screen-model", default=POINT_MASS, help="model of the screen (default point-mass)")
    p.add_argument("--popsize", type=int, help="candidates per generation (default cma's, 4 + 3 ln D)")
    p.add_argument(
        "--sigma0", type=float, default=DEFAULT_SIGMA0, help=f"CMA-ES initial step (default {DEFAULT_SIGMA0:g})"
    )
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="set a key in every candidate file, e.g. planner.turn_guard=false (repeatable)",
    )
    p.add_argument("--workers", type=int, help="processes (default: all cores); 0 = serial")
    p.add_argument("--dask", metavar="ADDRESS", help="run on a Dask cluster ('local' for a LocalCluster)")
    p.add_argument("--resume", action="store_true", help="continue the falsification in --out DIR")
    p.set_defaults(func=_handler)
