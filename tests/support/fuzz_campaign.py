"""A fuzz campaign (not part of the test suite: minutes, not seconds).

    .venv/bin/python tests/support/fuzz_campaign.py --files 2000 --sets 300 --seed 20240 [--workers 2] [--flight-s 2]

Mutates the bundled scenarios (values, keys, tables, bytes) and draws random ``--set``
arguments, then loads, flies (2 s of sim time at most) and writes each case as ``flowtrack run``
does, each under a 20 s alarm.  Prints the count of every outcome: refused (exit 2, one line),
passed, failed:<termination>, and the contract breaks (traceback, hang, dishonest PASS), with
the first few cases of each break.  Exit status 1 when anything broke the contract.
"""

from __future__ import annotations

import argparse
import collections
import multiprocessing
import random
import signal
import sys
import tempfile
import time
import traceback
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import fuzzgen

HANG_S = 20


class _Hang(Exception):
    pass


def _alarm(signum, frame):
    raise _Hang()


def make_cases(n_files: int, n_sets: int, seed: int) -> list[tuple[str, int, str]]:
    """(kind, case number, scenario file stem) for every case; the case is rebuilt from its seed."""
    rng = random.Random(seed)
    cases = [("file", i, rng.choice(fuzzgen.SCENARIOS).stem) for i in range(n_files)]
    cases += [("set", i, rng.choice(fuzzgen.SCENARIOS).stem) for i in range(n_sets)]
    return cases


def run_case(args: tuple[str, int, str, int, float]) -> tuple[str, str, float]:
    kind, i, stem, seed, flight_s = args
    rng = random.Random(f"{seed}-{kind}-{i}")
    source = fuzzgen.ROOT / "scenarios" / f"{stem}.toml"
    raw = fuzzgen.load_raw(source)
    signal.signal(signal.SIGALRM, _alarm)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        path = tmp / f"{stem}.toml"
        sets: list[str] = []
        if kind == "file":
            if rng.random() < 0.2:
                path.write_bytes(fuzzgen.text_mutation(source.read_text(), rng))
            else:
                path.write_text(fuzzgen.to_toml(fuzzgen.mutate(raw, rng)), encoding="utf-8")
        else:
            path.write_text(source.read_text())
            sets = [fuzzgen.random_set(raw, rng) for _ in range(rng.randint(1, 2))]
        label = f"{kind} {i} {stem} {sets}"
        signal.alarm(HANG_S)
        try:
            outcome = fuzzgen.check_case(path, sets, tmp / "out", max_flight_s=flight_s)
        except _Hang:
            outcome = "BROKEN:hang"
            label += " " + path.read_text(errors="replace")[:400] if kind == "file" else ""
        except fuzzgen.ContractBroken as exc:
            outcome = "BROKEN:contract"
            label += f" {exc}"
        except Exception:
            outcome = "BROKEN:traceback"
            label += " " + traceback.format_exc().splitlines()[-1]
        finally:
            signal.alarm(0)
    return outcome, label, time.perf_counter() - t0


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--files", type=int, default=2000)
    p.add_argument("--sets", type=int, default=300)
    p.add_argument("--seed", type=int, default=20240)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--flight-s", type=float, default=2.0, help="sim time flown per accepted case (at most)")
    a = p.parse_args()
    cases = [(k, i, stem, a.seed, a.flight_s) for k, i, stem in make_cases(a.files, a.sets, a.seed)]
    counts: collections.Counter = collections.Counter()
    by_kind: collections.Counter = collections.Counter()
    examples: dict[str, list[str]] = collections.defaultdict(list)
    slowest = 0.0
    t0 = time.perf_counter()
    ctx = multiprocessing.get_context("forkserver")
    with ctx.Pool(a.workers, maxtasksperchild=50) as pool:
        for (kind, *_), (outcome, label, seconds) in zip(cases, pool.imap(run_case, cases, chunksize=4)):
            counts[outcome] += 1
            by_kind[(kind, outcome.split(":")[0])] += 1
            slowest = max(slowest, seconds)
            if outcome.startswith("BROKEN") and len(examples[outcome]) < 5:
                examples[outcome].append(label)
    print(
        f"{len(cases)} cases ({a.files} files, {a.sets} --set cases), seed {a.seed}, {a.workers} workers, "
        f"flights of at most {a.flight_s:g} s, "
        f"{time.perf_counter() - t0:.0f} s wall, slowest case {slowest:.1f} s"
    )
    for outcome, n in sorted(counts.items()):
        print(f"  {outcome:28s} {n}")
    for (kind, outcome), n in sorted(by_kind.items()):
        print(f"  [{kind}] {outcome:22s} {n}")
    for outcome, labels in examples.items():
        print(outcome)
        for label in labels:
            print("   ", label)
    return 1 if any(o.startswith("BROKEN") for o in counts) else 0


if __name__ == "__main__":
    sys.exit(main())
