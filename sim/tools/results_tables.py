"""The tables of docs/results.md and the README's headline table, each rebuilt from its committed
data in docs/data/ (the ablation's CSV, the every-scenario results, the oracle and optgap
summaries, a bench JSON) with the sidecar that names where the numbers come from."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

from flowtrack.sim.batch.ablation_stats import POOLED, AblationRow, Estimate, PairedTest
from flowtrack.sim.batch.ablation_tables import markdown_table
from flowtrack.sim.batch.verdicts import Judgement, Verdict

#: The planners of the headline table: the ablation's mode and the name the table gives it.
PLANNERS = (("optimised", "lgvf-ifds"), ("lgvf-apf", "lgvf-apf"), ("l1-avoid", "l1-avoid"))


#: What each ``flowtrack bench --json`` key measures (a key missing here is printed without).
BENCH_KEYS = {
    "setup_ms_per_obstacle_box": "building the planner over 400 boxes of a 5 m size catalogue, fit caches emptied, per box",
    "planner_ms_mean": "planner cycle, optimisation and turn guard on, obstacle-field (10 obstacles), point-mass",
    "planner_ms_p99": "99th percentile of that cycle",
    "planner_ms_max": "the slowest cycle",
    "planner_ms_median": "the median cycle (a held choice re-scored, the guard beside it)",
    "planner_ms_mean_guard_alone": "the same flight again, the turn guard deciding on its own after the optimiser",
    "planner_ms_mean_1_thread": "the same flight again, numba's threads set to 1",
    "full_opt_ms_mean": "mean of the cycles that ran a full optimisation",
    "point_mass_rtf": "simulated seconds per wall second of that scenario",
    "ifds_ns_per_obstacle_eval": "time in the optimiser's kernels per obstacle evaluation, amortised",
    "optimizer_evals_per_full_opt": "median rollouts (screen, swarm and refinement) of a full optimisation",
    "pso_iterations_median": "median swarm iterations of a full optimisation",
    "optimizer_us_per_cycle": "inside the optimiser per planner cycle",
    "optimizer_kernel_share": "the share of that inside its kernels",
    "guard_us_per_cycle": "the turn guard's own share of the cycle",
    "guard_us_per_cycle_alone": "the turn guard's share when it decides alone: its kernel's whole time",
    "planner_other_us_per_cycle": "the rest: EKF, LGVF, the flow at the UAV and ahead, diagnostics (Python)",
    "optimizer_kernel_us_per_cycle": "the optimiser's share inside its kernels, µs per cycle",
    "optimizer_python_us_per_cycle": "the optimiser's share in the Python around its kernels, µs per cycle",
    "planner_ms_mean_lgvf_only": "the same scenario with no avoidance: EKF, LGVF, guidance (the cycle budget's floor)",
    "planner_ms_mean_without_optimizer": "the same scenario, IFDS and turn guard with the default coefficients",
    "planner_cycle_bare_steps_lgvf_only": "planner_ms_mean_lgvf_only in bare JSBSim steps",
    "planner_cycle_bare_steps_without_optimizer": "planner_ms_mean_without_optimizer in bare JSBSim steps",
    "optimizer_kernel_bare_steps": "optimizer_kernel_us_per_cycle in bare JSBSim steps",
    "optimizer_python_bare_steps": "optimizer_python_us_per_cycle in bare JSBSim steps",
    "jsbsim_bare_steps_per_s": "the aerosonde stepped with no autopilot or planner",
    "closed_loop_share_of_bare": "the aerosonde under its autopilot loops (120 Hz, guidance 10 Hz) over bare",
    "closed_loop_rtf_6dof": "the demo in 6-DOF, planner included, no recording",
    "demo_share_of_bare": "the whole demo loop over bare",
    "rrd_cost_share": "writing the demo's recording over its run time",
    "batch_scaling_2_workers": "process pool, 2 workers over 1, pool start included",
    "peak_rss_mb_per_worker": "peak resident memory of a batch worker",
    "gym_steps_per_s_point_mass": "env.step calls per second of flowtrack/Track-v0 on the demo",
    "gym_steps_per_s_6dof": "the same of flowtrack/Track6dof-v0",
    "kernel_serial_share": "share of the kernel calls run on one thread, the other cores being busy",
    "planner_ms_mean_loaded_1": "planner_ms_mean again, one busy process sharing the machine",
    "planner_ms_max_loaded_1": "planner_ms_max again, one busy process sharing the machine",
    "planner_ms_mean_1_thread_loaded_1": "planner_ms_mean_1_thread again, one busy process sharing the machine",
    "planner_cycle_bare_steps": "the planner cycle in bare JSBSim steps (planner_ms_mean x jsbsim_bare_steps_per_s / 1000)",
    "point_mass_rtf_share_of_bare": "point_mass_rtf over bare JSBSim's real-time factor (jsbsim_bare_steps_per_s / 120)",
    "compile_start_s": "a new process flying the demo's first 2 s (6-DOF) from an empty numba cache folder",
    "compile_start_compiled": "kernel specialisations that run compiled",
    "cold_start_s": "the same in a new cache folder holding only the first folder's pack (a machine the cache travelled to)",
    "cold_start_compiled": "kernel specialisations the cold run compiled (0: all travelled)",
    "warm_start_s": "the same again, from the cache the cold run used",
    "warm_start_compiled": "kernel specialisations the warm run compiled (0: all loaded)",
    "cold_over_warm_start": "cold_start_s over warm_start_s",
    "compile_over_warm_start": "compile_start_s over warm_start_s",
    "kernel_pack_mb": "size of that pack (flowtrack warmup --export), MB",
    "clutter_10k_setup_s": "the generated 10 000-building town (flowtrack generate clutter): from the table to the first tick",
    "clutter_cycle_ratio": "its planner_ms_mean over the same flight with only the buildings within 1 km",
    "clutter_planner_ms_mean": "planner_ms_mean over the whole town",
    "clutter_1km_planner_ms_mean": "planner_ms_mean over the buildings within 1 km of the target's path",
    "clutter_same_flight": "1 when both flights give the same trajectory",
}


# ----------------------------------------------------------------------------------------------
# Reading the data
# ----------------------------------------------------------------------------------------------
def meta(data: Path, name: str) -> dict:
    """The sidecar of ``docs/data/<name>``: commit, machine, command (and optionally a note)."""
    return json.loads((data / f"{name}.meta.json").read_text(encoding="utf-8"))


def provenance(data: Path, name: str, link: str) -> str:
    """The line printed under a table: where its numbers come from."""
    m = meta(data, name)
    note = f" {m['note']}" if m.get("note") else ""
    return (
        f"Data: [`docs/data/{name}`]({link}{name}), made by `{m['command']}` at commit "
        f"`{m['commit']}` on {m['machine']}.{note}"
    )


def float_cell(text: str) -> float:
    return math.nan if text in ("", "nan", None) else float(text)


def ablation(data: Path) -> tuple[list[AblationRow], list[PairedTest]]:
    """The rows and paired tests of an ``ablation.csv`` (``flowtrack ablate``), rebuilt."""
    counts: dict[tuple, dict] = {}
    tests = []
    with open(data / "ablation.csv", newline="", encoding="utf-8") as f:
        for r in csv.DictReader(f):
            if r["kind"] == "paired":
                first, second = r["mode"].split(" - ")
                verdict, _, why = r["note"].partition(": ")
                est = Estimate(int(r["n"]), float_cell(r["value"]), float_cell(r["ci_low"]), float_cell(r["ci_high"]))
                tests.append(
                    PairedTest(
                        r["scenario"],
                        first,
                        second,
                        r["metric"],
                        int(r["n"]),
                        est,
                        float_cell(r["p_value"]),
                        verdict == Verdict.UNCHANGED.value,
                        Judgement(Verdict(verdict), why, int(r["n"])),
                    )
                )
                continue
            c = counts.setdefault((r["scenario"], r["mode"]), {"estimates": {}})
            if r["kind"] == "count":
                c[r["metric"]] = int(float(r["value"]))
            elif r["kind"] == "worst":
                c["worst"] = float_cell(r["value"])
            elif r["kind"] == "mean":
                c["estimates"][r["metric"]] = Estimate(
                    int(r["n"]), float_cell(r["value"]), float_cell(r["ci_low"]), float_cell(r["ci_high"])
                )
            elif r["metric"] == "oracle_standoff_rms_m":
                c["oracle"] = float_cell(r["value"])
    rows = [
        AblationRow(
            s,
            m,
            c["runs"],
            c["errors"],
            c["aborted"],
            c["unsettled"],
            c["runs_with_collision"],
            c["worst"],
            c["estimates"],
            c.get("oracle", math.nan),
        )
        for (s, m), c in counts.items()
    ]
    return rows, tests


def markdown_rows(text: str) -> list[list[str]]:
    """The body cells of the first Markdown table in ``text``."""
    lines = [ln for ln in text.splitlines() if ln.startswith("|")]
    return [[c.strip() for c in ln.strip("|").split("|")] for ln in lines[2:]]


# ----------------------------------------------------------------------------------------------
# The tables
# ----------------------------------------------------------------------------------------------
def table_lines(head: list[str], body: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + ["| " + " | ".join(b) + " |" for b in body]


def fmt_number(x: float, digits: int) -> str:
    return "–" if not math.isfinite(x) else f"{x:.{digits}f}"


def headline_table(rows: list[AblationRow]) -> list[str]:
    """Per obstacle scenario and pooled: lgvf-ifds, the two baselines and the oracle."""
    by = {(r.scenario, r.mode): r for r in rows}
    scenarios = sorted({r.scenario for r in rows} - {POOLED}) + [POOLED]
    body = []
    for s in scenarios:
        for mode, label in PLANNERS:
            r = by.get((s, mode))
            if r is None:
                continue
            e = r.estimates
            settled = e["standoff_error_rms_settled_m"]
            st = (
                "– (none settled)"
                if settled.n == 0
                else f"{settled.mean:.2f} ({r.measured - r.unsettled}/{r.measured})"
            )
            ratio = r.standoff_over_oracle
            rt = "–" if not math.isfinite(ratio) else ("> 1000" if ratio > 1000 else f"{ratio:.1f}")
            body.append(
                [
                    s,
                    label,
                    f"{r.runs_with_collision}/{r.measured}",
                    f"{e['min_clearance_m'].mean:.1f} ({r.worst_min_clearance_m:.1f})",
                    st,
                    rt,
                    f"{e['planner_ms_mean'].mean:.2f}",
                ]
            )
        oracle = by.get((s, "optimised"))
        if oracle is not None and math.isfinite(oracle.oracle_m):
            body.append(
                [
                    s,
                    "oracle (file seed)",
                    "0/1",
                    "–",
                    "–",
                    f"its standoff RMS after settle_s: {oracle.oracle_m:.3g} m",
                    "offline",
                ]
            )
    return table_lines(
        [
            "scenario",
            "planner",
            "runs with a collision",
            "min clearance m (worst)",
            "settled standoff RMS m (settled runs)",
            "standoff RMS after settle_s ÷ oracle's",
            "planner ms mean",
        ],
        body,
    )


def ablation_tables(rows: list[AblationRow], tests: list[PairedTest]) -> list[str]:
    """The pooled rows of every mode; optimised − fixed per scenario, every comparison pooled."""
    shown = [t for t in tests if t.second == "fixed" or t.scenario == POOLED]
    order = {m: i for i, m in enumerate(dict.fromkeys(t.second for t in tests))}
    shown.sort(key=lambda t: (order[t.second] > 0, order[t.second], t.scenario == POOLED))
    return markdown_table([r for r in rows if r.scenario == POOLED], shown).rstrip("\n").splitlines()


def every_scenario_table(data: Path) -> list[str]:
    """The seed-index-0 rows of ``flowtrack batch scenarios/ --seeds 2``: each file as it stands."""
    with open(data / "every-scenario.csv", newline="", encoding="utf-8") as f:
        rows = [r for r in csv.DictReader(f) if r["seed_index"] == "0"]

    def cell(key: str, digits: int) -> str:
        return fmt_number(float_cell(r[key]), digits)

    body = []
    for r in sorted(rows, key=lambda r: r["scenario"]):
        verdict = "pass" if r["passed"] == "true" else "fail: " + r["expect_failed"]
        body.append(
            [
                r["scenario"],
                r["model"],
                r["collisions"],
                cell("min_clearance_m", 1),
                cell("standoff_error_rms_m", 2),
                cell("standoff_error_max_m", 1),
                cell("height_error_rms_m", 2),
                cell("settle_time_s", 1),
                cell("target_estimate_rmse_m", 2),
                f"{cell('planner_ms_mean', 2)}/{cell('planner_ms_max', 1)}",
                cell("wall_time_s", 1),
                verdict,
            ]
        )
    return table_lines(
        [
            "scenario",
            "model",
            "collisions",
            "min clearance m",
            "standoff RMS m",
            "standoff max m",
            "height RMS m",
            "settle s",
            "est. RMSE m",
            "planner ms mean/max",
            "wall s",
            "expect",
        ],
        body,
    )


def oracle_table(data: Path) -> list[str]:
    """``flowtrack oracle --table scenarios/`` as it printed it (its own Markdown table)."""
    text = (data / "oracle-table.txt").read_text(encoding="utf-8")
    head = [c.strip() for c in text.splitlines()[0].strip("|").split("|")]
    lines = table_lines(head, markdown_rows(text))
    lines[1] = "|---|" + "---:|" * (len(head) - 1)
    return lines


def optgap_table(data: Path) -> list[str]:
    """The summaries of ``flowtrack optgap SCENARIO --json``, one per obstacle scenario."""
    runs = json.loads((data / "optgap.json").read_text(encoding="utf-8"))
    body = [
        [
            name,
            str(d["cycles"]),
            f"{d['attained_fraction_median']:.3f}",
            f"{d['attained_fraction_p10']:.3f}",
            f"{d['share_attained_ge_0_9']:.3f}",
            f"{d['realtime_evaluations'] / d['cycles']:.0f}",
            f"{d['offline_solve_cpu_s']:.0f}",
        ]
        for name, d in sorted(runs.items())
    ]
    return table_lines(
        [
            "scenario",
            "full optimisations",
            "median",
            "p10",
            "share ≥ 0.9",
            "real-time rollouts per full optimisation",
            "offline solve CPU s",
        ],
        body,
    )


def speed_table(data: Path) -> list[str]:
    """Every key of one ``flowtrack bench --json`` run, described where :data:`BENCH_KEYS` knows it."""
    bench = json.loads((data / "bench.json").read_text(encoding="utf-8"))
    body = [[f"`{k}`", f"{v:.4g}", BENCH_KEYS.get(k, "")] for k, v in sorted(bench.items())]
    return table_lines(["key", "value", "what"], body)
