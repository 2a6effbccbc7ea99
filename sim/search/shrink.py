"""``flowtrack shrink FILE --until "collisions > 0" [--model M] [--seed N] --out DIR``.

Reduce a failing scenario while it still fails (the ``--until`` condition, :mod:`.until`): every
candidate reduction is flown, and kept only when the condition still holds.  The reductions, in
passes until one pass keeps nothing:

1. shorten ``duration_s`` (bisection to :data:`DURATION_STEP_S`);
2. remove obstacles: none at all, else delta debugging (Zeller's *ddmin*: halves, then smaller
   chunks and their complements, until removing any single obstacle makes the failure go);
3. drop the environment: no ``[environment]``, else no turbulence, else no wind;
4. simplify the target: parked, else no legs, else fewer waypoints (ddmin, at least two);
5. round values: every number of the UAV, target, obstacles and environment to whole units,
   else to one decimal.

It writes ``DIR/<name>-min.toml`` (the smallest file that still fails, flown with the same model
and seed, which the file then names), ``DIR/steps.md`` and ``DIR/steps.json`` (every flight: what
was tried, whether it still failed, the values the condition read).

Exit status: 0 shrunk; 1 the input does not fail (nothing to shrink); 2 a usage error (a file the
loader refuses, an ``--until`` that does not parse).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

from flowtrack.sim.scenario.loader import read_table
from flowtrack.sim.scenario.spec import ScenarioError, one_line
from flowtrack.sim.search.ledger import atomic_write
from flowtrack.sim.search.until import Until, UntilError, parse_until

DURATION_STEP_S = 1.0
MAX_PASSES = 4
_ROUNDED_TABLES = ("uav", "target", "obstacles", "environment")


@dataclass(frozen=True, slots=True)
class Step:
    flight: int
    pass_: int
    action: str
    still_fails: bool
    values: str
    duration_s: float


@dataclass
class Shrinker:
    raw: dict
    file: Path
    until: Until
    model: str | None = None
    seed: int | None = None
    log: Callable[[str], None] = lambda text: None
    steps: list[Step] = field(default_factory=list)
    pass_: int = 0
    _seen: dict[str, bool] = field(default_factory=dict)

    def fly(self, raw: dict):
        """The run of ``raw`` with the shrink's model and seed; None when it cannot be flown."""
        from flowtrack.sim.run.loop import run_scenario
        from flowtrack.sim.scenario.loader import parse_scenario

        raw = json.loads(json.dumps(raw))
        if self.model is not None:
            raw.setdefault("uav", {})["model"] = self.model
        if self.seed is not None:
            raw["seed"] = self.seed
        try:
            scenario = parse_scenario(raw, self.file)
        except ScenarioError:
            return None
        try:
            return run_scenario(scenario)
        except Exception as exc:
            from flowtrack.sim.vehicles.jsbsim_fdm import JsbsimModelError

            if isinstance(exc, JsbsimModelError):  # e.g. no trim at the reduced start
                return None
            raise

    def attempt(self, candidate: dict, action: str) -> bool:
        """Fly ``candidate``; keep it (and say so) when it still fails."""
        key = json.dumps(candidate, sort_keys=True)
        if key in self._seen:
            if self._seen[key]:
                self.raw = candidate
            return self._seen[key]
        result = self.fly(candidate)
        fails = result is not None and self.until.holds(result)
        values = "cannot be flown" if result is None else self.until.describe(result)
        self._seen[key] = fails
        self.steps.append(
            Step(len(self.steps) + 1, self.pass_, action, fails, values, float(candidate.get("duration_s", 0.0)))
        )
        if fails:
            self.raw = candidate
            if len(self.steps) > 1:
                self.log(f"  kept: {action} ({values})")
        return fails

    # -- reductions ----------------------------------------------------------------------------
    def duration(self) -> bool:
        hi = float(self.raw["duration_s"])
        lo, changed = 0.0, False
        while hi - lo > DURATION_STEP_S:
            mid = math.ceil((lo + hi) / 2.0 / DURATION_STEP_S) * DURATION_STEP_S
            if mid >= hi:
                break
            if self.attempt({**self.raw, "duration_s": mid}, f"duration_s {hi:g} -> {mid:g} s"):
                hi, changed = mid, True
            else:
                lo = mid
        return changed

    def obstacles(self) -> bool:
        obs = list(self.raw.get("obstacles", []))
        if not obs:
            return False
        if self.attempt({**self.raw, "obstacles": []}, f"obstacles: remove all {len(obs)}"):
            return True

        def fails(keep: list[int]) -> bool:
            names = [obs[i].get("name", str(i)) for i in keep]
            shown = ", ".join(names) if len(names) <= 4 else f"{', '.join(names[:4])}, ..."
            return self.attempt(
                {**self.raw, "obstacles": [obs[i] for i in keep]},
                f"obstacles: keep {len(keep)} of {len(obs)} ({shown})",
            )

        kept = ddmin(list(range(len(obs))), fails)
        return len(kept) < len(obs)

    def environment(self) -> bool:
        env = self.raw.get("environment")
        if not env:
            return False
        rest = {k: v for k, v in self.raw.items() if k != "environment"}
        if self.attempt(rest, "environment: remove (no wind, no turbulence)"):
            return True
        changed = False
        if env.get("turbulence", "none") != "none":
            changed |= self.attempt(
                {**self.raw, "environment": {**env, "turbulence": "none"}}, "environment: no turbulence"
            )
        env = self.raw["environment"]
        if any(env.get("wind_mps", [0.0, 0.0, 0.0])):
            changed |= self.attempt(
                {**self.raw, "environment": {**env, "wind_mps": [0.0, 0.0, 0.0]}}, "environment: no wind"
            )
        return changed

    def target(self) -> bool:
        t = self.raw["target"]
        parked = {"position_m": t["position_m"], "velocity_mps": [0.0, 0.0, 0.0]}
        if t != parked and self.attempt({**self.raw, "target": parked}, "target: parked at its start"):
            return True
        if t.get("legs") and self.attempt(
            {**self.raw, "target": {k: v for k, v in t.items() if k != "legs"}}, "target: no legs (constant velocity)"
        ):
            return True
        points = list(t.get("waypoints_m", []))
        if len(points) > 2:

            def fails(keep: list[int]) -> bool:
                return len(keep) >= 2 and self.attempt(
                    {**self.raw, "target": {**t, "waypoints_m": [points[i] for i in keep]}},
                    f"target: keep {len(keep)} of {len(points)} waypoints",
                )

            return len(ddmin(list(range(len(points))), fails)) < len(points)
        return False

    def round_values(self) -> bool:
        for digits in (0, 1):
            candidate = {k: (_rounded(v, digits) if k in _ROUNDED_TABLES else v) for k, v in self.raw.items()}
            if candidate == self.raw:
                return False
            if self.attempt(candidate, f"round values to {digits} decimals"):
                return True
        return False

    def run(self) -> None:
        for self.pass_ in range(1, MAX_PASSES + 1):
            changed = False
            for reduce in (self.duration, self.obstacles, self.environment, self.target, self.round_values):
                changed |= reduce()
            if not changed:
                break


def _rounded(value, digits: int):
    if isinstance(value, float):
        r = round(value, digits)
        return float(r) if digits else float(int(r))
    if isinstance(value, list):
        return [_rounded(v, digits) for v in value]
    if isinstance(value, dict):
        return {k: _rounded(v, digits) for k, v in value.items()}
    return value


def ddmin(items: Sequence[int], fails: Callable[[list[int]], bool]) -> list[int]:
    """Zeller's ddmin: a 1-minimal subset of ``items`` for which ``fails`` holds (it holds for all)."""
    items, n = list(items), 2
    while len(items) >= 2:
        size = math.ceil(len(items) / n)
        chunks = [items[i : i + size] for i in range(0, len(items), size)]
        for chunk in chunks:
            if fails(chunk):
                items, n = chunk, 2
                break
        else:
            for chunk in chunks:
                rest = [i for i in items if i not in chunk]
                if len(chunks) > 2 and fails(rest):  # with two chunks the complements were tried above
                    items, n = rest, max(n - 1, 2)
                    break
            else:
                if n >= len(items):
                    break
                n = min(len(items), 2 * n)
    return items


def _minimal_name(name: str) -> str:
    return f"{name[:60]}-min"


def shrink(
    path: Path,
    until: Until,
    out_dir: Path,
    model: str | None = None,
    seed: int | None = None,
    log: Callable[[str], None] = lambda text: None,
) -> tuple[Shrinker, Path | None]:
    """Shrink the scenario at ``path``; (the shrinker, the minimal file or None when the input does not fail)."""
    from flowtrack.sim.scenario.loader import load_scenario
    from flowtrack.sim.scenario.toml_writer import to_toml

    scenario = load_scenario(path, model=model, seed=seed)  # a bad file is a usage error, before any flight
    raw = read_table(path)
    s = Shrinker(raw, path, until, model, seed if seed is not None else scenario.seed, log)
    s.pass_ = 0
    if not s.attempt(raw, "the input as given"):
        return s, None
    s.run()
    out_dir.mkdir(parents=True, exist_ok=True)
    final = json.loads(json.dumps(s.raw))
    final["name"] = _minimal_name(scenario.name)
    final.setdefault("uav", {})["model"] = scenario.uav.model
    final["seed"] = s.seed
    minimal = out_dir / f"{final['name']}.toml"
    kept = [st for st in s.steps if st.still_fails]
    head = (
        f"# flowtrack shrink {path.name} --until {json.dumps(until.text)}: {len(s.steps)} flights, "
        f"{len(kept) - 1} reductions kept (steps.md)\n"
    )
    atomic_write(minimal, head + to_toml(final))
    atomic_write(out_dir / "steps.json", json.dumps([asdict(st) for st in s.steps], indent=2) + "\n")
    lines = [
        f"# flowtrack shrink: {path.name}",
        "",
        f"Until `{until.text}`, model {scenario.uav.model}, seed {s.seed}: "
        f"{len(s.steps)} flights, minimal file `{minimal.name}`.",
        "",
        "| flight | pass | tried | still fails | values | duration s |",
        "|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {st.flight} | {st.pass_} | {st.action} | {'yes' if st.still_fails else 'no'} | {st.values} | "
        f"{st.duration_s:g} |"
        for st in s.steps
    ]
    atomic_write(out_dir / "steps.md", "\n".join(lines) + "\n")
    return s, minimal


def _handler(args: argparse.Namespace) -> int:
    try:
        until = parse_until(args.until)
        s, minimal = shrink(
            Path(args.file), until, Path(args.out), args.model, args.seed, log=lambda text: print(text, file=sys.stderr)
        )
    except UntilError as exc:
        print(f"flowtrack shrink: error: {one_line(str(exc))}", file=sys.stderr)
        return 2
    except ScenarioError as exc:
        print(f"flowtrack shrink: error: {exc.message}", file=sys.stderr)
        return 2
    if minimal is None:
        print(
            f"flowtrack shrink: {args.file} does not fail: --until {json.dumps(until.text)} is false "
            f"({s.steps[0].values}); nothing to shrink",
            file=sys.stderr,
        )
        return 1
    first = read_table(args.file)
    print(
        f"shrunk {args.file}: obstacles {len(first.get('obstacles', []))} -> {len(s.raw.get('obstacles', []))}, "
        f"duration_s {first['duration_s']:g} -> {s.raw['duration_s']:g}, {len(s.steps)} flights"
    )
    print(f"  wrote {minimal} and {Path(args.out) / 'steps.md'}")
    return 0


def register_cli(subparsers) -> None:
    p = subparsers.add_parser(
        "shrink",
        help="reduce a failing scenario to a minimal file that still fails",
        description="Reduce a failing scenario while the --until condition still holds: "
        "shorter, fewer obstacles (delta debugging), no wind, a simpler target, "
        "rounder numbers; write the minimal file and every step.",
    )
    p.add_argument("file", metavar="FILE", help="the failing scenario file")
    p.add_argument(
        "--until",
        required=True,
        metavar="CONDITION",
        help='what failing means, e.g. "collisions > 0" or "min_clearance_m < 5 and collisions == 0"',
    )
    p.add_argument("--model", help="fly this model instead of the file's uav.model")
    p.add_argument("--seed", type=int, help="fly this seed instead of the file's")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.set_defaults(func=_handler)
