"""planner/ must stay pure numerics: it never imports sim, jsbsim or rerun (checked on source
and at run time), and only the adapter modules import JSBSim and Rerun."""

import ast
import subprocess
import sys

from conftest import ROOT

FORBIDDEN_IN_PLANNER = {"sim", "jsbsim", "rerun"}


def imported_modules(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name.split(".")[0]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module.split(".")[0]


def test_planner_sources_never_import_sim_jsbsim_or_rerun():
    bad = [(p.name, m) for p in (ROOT / "planner").glob("*.py") for m in imported_modules(p)
           if m in FORBIDDEN_IN_PLANNER]
    assert not bad, bad


def test_importing_the_planner_loads_none_of_them():
    code = ("import sys, planner.planner, planner.types; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in {'sim', 'jsbsim', 'rerun'}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.strip() == "[]", out.stdout


def test_one_module_owns_each_outside_convention():
    # tomllib: the scenario schema (scenario.py), the aircraft data schema (aircraft_data.py) and
    # TOML literals of --set/--grid values (batch.py); nothing else reads TOML.
    owners = {"jsbsim": {"jsbsim_fdm.py"}, "rerun": {"recording.py"},
              "tomllib": {"scenario.py", "aircraft_data.py", "batch.py"}}
    for module, allowed in owners.items():
        users = {p.name for p in (ROOT / "sim").glob("*.py") if module in set(imported_modules(p))}
        assert users <= allowed, f"{module} imported by {sorted(users - allowed)}"
