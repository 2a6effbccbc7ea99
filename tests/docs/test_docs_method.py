"""docs/method.md stays true: its stated constants, defaults, κ values and equations vs the code.

If a test here fails after a deliberate code change, update docs/method.md (and this file).
"""

from __future__ import annotations

import importlib
import math
import operator
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from flowtrack.planner.avoidance.surrogate import surrogate_from_geometry
from flowtrack.planner.config import PlannerConfig
from flowtrack.planner.guidance import field as lgvf_field
from flowtrack.planner.lgvf_ifds import LgvfIfdsPlanner
from flowtrack.planner.types import ObstacleGeometry, Orbit, Shape, UavLimits

DOC = Path(__file__).resolve().parents[2] / "docs" / "method.md"
FORMAT = Path(__file__).resolve().parents[2] / "docs" / "scenario-format.md"

# κ is printed to 3 decimals in the doc; the pad and sampling move it by < 5e-4.
KAPPA_ABS_TOL = 6e-4
# The doc's dV/dt expression is exact algebra; a central difference of V along u with a
# 1e-3 s step has relative truncation error ~1e-6 on these magnitudes.
LYAPUNOV_REL_TOL = 1e-5


def test_doc_exists_and_names_the_tags():
    text = DOC.read_text(encoding="utf-8")
    assert "**paper**" in text and "**ours**" in text
    for needle in ("weight_track", "κ", "Γ_safe", "encounter_horizon", "settle_time_s"):
        assert needle in text


def table_rows(text: str, header: str) -> list[list[str]]:
    """The body rows of the Markdown table whose header row starts with ``header``, as cells."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(header))
    rows = []
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip().strip("|").split(" | ")])
    return rows


def doc_value(text: str):
    """A value cell of the doc (Python literal syntax, with ``pi`` allowed)."""
    return eval(text, {"__builtins__": {}}, {"pi": math.pi})


def test_table_parser_reads_a_table():
    rows = table_rows("x\n| a | b |\n|---|---|\n| `k` | 1 |\n| `j` | pi / 2 |\nafter", "| a |")
    assert rows == [["`k`", "1"], ["`j`", "pi / 2"]] and doc_value(rows[1][1]) == math.pi / 2


CONSTANTS = table_rows(DOC.read_text(encoding="utf-8"), "| constant | value |")


def test_the_constants_table_lists_the_tuning_constants():
    names = {row[0].strip("`") for row in CONSTANTS}
    assert len(CONSTANTS) >= 30
    assert {
        "flowtrack.planner.optimize.rules.WORK_BUDGET",
        "flowtrack.planner.avoidance.guard.GRAZE_FRACTION",
        "flowtrack.planner.optimize.pso.PSO_INERTIA",
    } <= names


@pytest.mark.parametrize("row", CONSTANTS, ids=[r[0].strip("`") for r in CONSTANTS])
def test_constants_table_matches_the_code(row):
    """docs/method.md §10 states each constant's value; the code must have that value."""
    module, _, name = row[0].strip("`").rpartition(".")
    actual = getattr(importlib.import_module(module), name)
    assert actual == pytest.approx(doc_value(row[1]), rel=1e-12), f"{row[0]}: doc {row[1]}, code {actual!r}"


def documented_planner_keys():
    """(key, default text) of every row of docs/scenario-format.md's planner-key table (None: required)."""
    rows = table_rows(FORMAT.read_text(encoding="utf-8"), "| key | block.field | type |")
    return [(row[0].strip("`"), None if row[4] == "required" else row[4].strip("`")) for row in rows]


MINIMAL = """format = 1
name = "doc-defaults"
duration_s = 10.0
[uav]
model = "point-mass"
position_m = [0.0, -300.0, 100.0]
heading_deg = 90.0
speed_mps = 20.0
[target]
position_m = [0.0, 0.0, 0.0]
velocity_mps = [0.0, 0.0, 0.0]
[planner]
standoff_radius_m = 150.0
standoff_height_m = 100.0
"""


def test_documented_planner_key_table_covers_the_config():
    keys = {k for k, _ in documented_planner_keys()}
    assert {"rho0", "weight_track", "turn_guard", "horizon_max_steps", "pso_particles"} <= keys


@pytest.mark.parametrize("key, default", [kv for kv in documented_planner_keys() if kv[1] is not None])
def test_documented_planner_defaults_are_the_loaders(tmp_path, key, default):
    """Setting a key to the documented default changes nothing: the docs state the real default."""
    from flowtrack.sim.scenario.loader import load_scenario

    path = tmp_path / "s.toml"
    path.write_text(MINIMAL)
    implicit = load_scenario(path).planner
    explicit = load_scenario(path, overrides={f"planner.{key}": tomllib.loads(f"v = {default}")["v"]}).planner
    assert explicit == implicit, f"docs/scenario-format.md says planner.{key} defaults to {default}"


def test_symbol_table_defaults_match_the_config():
    """The defaults column of docs/method.md §1 for the PlannerConfig fields (``avoidance.rho0``)."""
    c = PlannerConfig.from_keys(standoff_radius_m=150.0, standoff_height_m=100.0)

    def field(name):
        try:
            return operator.attrgetter(name)(c)
        except AttributeError:
            return None

    rows = table_rows(DOC.read_text(encoding="utf-8"), "| symbol | code | meaning | unit | default |")
    checked = 0
    for _, code, _, _, default in rows:
        names = [n.strip("`") for n in code.split(", ")]
        values = [v.strip() for v in default.split(",")]
        if default in ("", "scenario") or len(names) != len(values) or any(field(n) is None for n in names):
            continue
        for n, v in zip(names, values):
            actual = field(n)
            actual = actual.name.lower() if hasattr(actual, "name") else actual
            expected = v.lower() if not v.replace(".", "").isdigit() else float(v)
            assert actual == expected, f"docs/method.md §1: {n} default {v}, code {actual!r}"
            checked += 1
    assert checked >= 5


def test_planner_target_tracker_is_not_a_ground_target():
    """The doc says the planner does not enable the tracker's ground-target option."""
    lim = UavLimits(20.0, math.radians(30), math.radians(15), math.radians(15), 20.0, 3000.0)
    p = LgvfIfdsPlanner(PlannerConfig.from_keys(standoff_radius_m=150.0, standoff_height_m=100.0), lim, [])
    assert p.tracker.ground_target is False


def kappa_rows():
    """(geometry, κ) of the κ table of docs/method.md §4.1, parsed from its labels."""
    out = []
    for label, value in table_rows(DOC.read_text(encoding="utf-8"), "| shape (geometry) | κ |"):
        nums = [float(x) for x in re.findall(r"[\d.]+", label)]
        kappas = [float(x) for x in re.findall(r"\d\.\d{3}", value)]
        shape = label.split()[0]
        if shape == "sphere":
            out.append((ObstacleGeometry(Shape.SPHERE, (0, 0, 0), radius_m=nums[0]), kappas[0]))
        elif shape in ("cylinder", "cone"):
            out.append((ObstacleGeometry(Shape(shape), (0, 0, 0), radius_m=nums[0], height_m=nums[1]), kappas[0]))
        elif shape == "box":
            out.append((ObstacleGeometry(Shape.BOX, (0, 0, 0), size_m=tuple(nums[:3])), kappas[0]))
        elif shape == "ellipsoid":
            out.append((ObstacleGeometry(Shape.ELLIPSOID, (0, 0, 0), semi_axes_m=tuple(nums[:3])), kappas[0]))
            more = [float(x) for x in re.findall(r"[\d.]+", value.split("for", 1)[1])] if "for" in value else []
            if len(more) == 3:
                out.append((ObstacleGeometry(Shape.ELLIPSOID, (0, 0, 0), semi_axes_m=tuple(more)), kappas[1]))
        else:
            raise AssertionError(f"κ table row {label!r}: unknown shape")
    return out


def test_kappa_table_has_every_shape():
    assert {g.shape for g, _ in kappa_rows()} >= {Shape.SPHERE, Shape.CYLINDER, Shape.BOX, Shape.CONE, Shape.ELLIPSOID}


@pytest.mark.parametrize("geometry, kappa", kappa_rows())
def test_kappa_table(geometry, kappa):
    assert surrogate_from_geometry(geometry, 10.0).scale == pytest.approx(kappa, abs=KAPPA_ABS_TOL)


def _V(rel, r_d, H_s, C=1.0):
    r2 = rel[0] ** 2 + rel[1] ** 2
    return (r2 - r_d**2) ** 2 + C * H_s**2 * math.log(math.cosh(rel[2] / H_s))


@pytest.mark.parametrize(
    "p, tv",
    [
        ((400.0, -250.0, 180.0), (0.0, 0.0, 0.0)),
        ((60.0, 30.0, 40.0), (5.0, -3.0, 0.0)),
        ((-170.0, 90.0, 130.0), (-6.0, 2.0, 0.0)),
    ],
)
def test_lyapunov_derivative_formula_of_section_3(p, tv):
    """dV/dt = α/√(1+s_z²)·(−4r(r²−r_d²)²/(r²+r_d²) − C H_s tanγ_c tanh²(e/H_s)), C = 1."""
    r_d, h_star, H_s, gc, V0 = 150.0, 100.0, 40.0, math.radians(15.0), 20.0
    tv = np.array(tv)
    u = lgvf_field.lgvf_velocity(p, (0.0, 0.0, 0.0), tv, r_d, h_star, H_s, gc, V0, Orbit.CCW)
    rel0 = np.array(p) - np.array([0.0, 0.0, h_star])  # height error e in the z slot
    w = u - tv  # the relative velocity α d
    h = 1e-3
    numeric = (_V(rel0 + h * w, r_d, H_s) - _V(rel0 - h * w, r_d, H_s)) / (2 * h)
    r = math.hypot(rel0[0], rel0[1])
    e = rel0[2]
    s_z = -math.tan(gc) * math.tanh(e / H_s)
    alpha = float(np.linalg.norm(w))  # ‖α d‖ = α since d is a unit vector
    analytic = (
        alpha
        / math.sqrt(1 + s_z**2)
        * (-4 * r * (r * r - r_d**2) ** 2 / (r * r + r_d**2) - H_s * math.tan(gc) * math.tanh(e / H_s) ** 2)
    )
    assert analytic <= 0.0
    assert numeric == pytest.approx(analytic, rel=LYAPUNOV_REL_TOL)
