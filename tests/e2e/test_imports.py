"""The architecture, checked on the source: the import graph of ``flowtrack.planner``,
``flowtrack.sim`` and ``flowtrack.gym`` has no cycle (module-level or inside functions),
``planner/`` never imports the simulator, and each outside dependency is imported by the one
module or package that owns it."""

import ast
import subprocess
import sys
from pathlib import Path

from conftest import ROOT

PACKAGES = ("planner", "sim", "gym")


def module_name(path: Path) -> str:
    """``sim/batch/plan.py`` -> ``flowtrack.sim.batch.plan``; ``sim/batch/__init__.py`` -> ``flowtrack.sim.batch``."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(["flowtrack", *parts])


def source_modules() -> dict[str, Path]:
    return {module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def imports_of(path: Path, name: str, known: set[str]) -> set[str]:
    """Every module ``path`` imports, anywhere in it, as absolute names (relative imports resolved;
    ``from pkg import sub`` counts as importing the module ``pkg.sub`` when that is a module)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            for alias in node.names:
                sub = f"{mod}.{alias.name}"
                out.add(sub if sub in known else mod)
    return out


def import_graph() -> dict[str, set[str]]:
    mods = source_modules()
    known = set(mods)
    return {name: {m for m in imports_of(path, name, known) if m in known and m != name} for name, path in mods.items()}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, found, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_graph_sees_every_module_and_its_imports():
    graph = import_graph()
    assert "flowtrack.sim.run.loop" in graph and "flowtrack.planner.lgvf_ifds" in graph
    # function-level imports count: the loop imports the JSBSim adapter only inside a function
    assert "flowtrack.sim.vehicles.jsbsim_fdm" in graph["flowtrack.sim.run.loop"]


def test_cycle_finder_finds_a_planted_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycles():
    found = cycles(import_graph())
    assert not found, f"import cycles: {found}"


def external_users(dependency: str) -> set[str]:
    mods = source_modules()
    known = set(mods)
    return {
        name
        for name, path in mods.items()
        if any(m == dependency or m.startswith(dependency + ".") for m in imports_of(path, name, known))
    }


def test_planner_sources_never_import_the_simulator_jsbsim_or_rerun():
    for dependency in ("flowtrack.sim", "sim", "jsbsim", "rerun"):
        users = {m for m in external_users(dependency) if m.startswith("flowtrack.planner")}
        assert not users, f"{dependency} imported by {sorted(users)}"


def test_importing_the_planner_loads_none_of_them():
    code = (
        "import sys, flowtrack.planner.lgvf_ifds, flowtrack.planner.types; "
        "print(sorted(m for m in sys.modules if m.split('.')[0] in {'sim', 'jsbsim', 'rerun'} "
        "or m.startswith('flowtrack.sim')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


#: Each outside dependency and the modules (or packages, by prefix) allowed to import it.
OWNERS = {
    "jsbsim": ("flowtrack.sim.vehicles.jsbsim_fdm",),
    "rerun": ("flowtrack.sim.recording.",),  # the recording package: writer, layout, series, stream, shapes, diff
    "pyarrow": ("flowtrack.sim.recording.stream",),
    # the scenario schema, the aircraft-data schema, TOML literals of --set/--grid values, and the
    # pytest plugin telling scenario files from other TOML files
    "tomllib": (
        "flowtrack.sim.scenario.loader",
        "flowtrack.sim.vehicles.aircraft_data",
        "flowtrack.sim.scenario.overrides",
        "flowtrack.sim.tools.pytest_plugin",
    ),
    "distributed": ("flowtrack.sim.batch.",),
    "dask": ("flowtrack.sim.batch.",),
    "matplotlib": ("flowtrack.sim.batch.",),
    "tqdm": ("flowtrack.sim.batch.", "flowtrack.sim.run.progress"),
    "filterpy": ("flowtrack.planner.estimation.tracker",),
    "casadi": ("flowtrack.sim.oracle.nlp",),
    "cma": ("flowtrack.sim.search.strategies",),
    "gymnasium": ("flowtrack.gym", "flowtrack.gym."),  # the optional gym extra: nothing outside flowtrack.gym needs it
}


def test_one_module_owns_each_outside_dependency():
    for dependency, allowed in OWNERS.items():
        users = external_users(dependency)
        stray = {u for u in users if not any(u == a or (a.endswith(".") and u.startswith(a)) for a in allowed)}
        assert not stray, f"{dependency} imported by {sorted(stray)}; only {allowed} may"


#: Import names of the third-party packages and the distribution that provides each.
DISTRIBUTION_OF = {
    "jsbsim": "jsbsim",
    "numpy": "numpy",
    "scipy": "scipy",
    "filterpy": "filterpy",
    "rerun": "rerun-sdk",
    "pyarrow": "pyarrow",
    "numba": "numba",
    "llvmlite": "llvmlite",
    "distributed": "dask",
    "dask": "dask",
    "tqdm": "tqdm",
    "matplotlib": "matplotlib",
    "pytest": "pytest",
    "casadi": "casadi",
    "cma": "cma",
    "gymnasium": "gymnasium",
}


def test_every_imported_package_is_declared():
    import re
    import sys
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    declared = {
        re.split(r"[\[<>=!~ ]", d, maxsplit=1)[0].lower()
        for d in project["dependencies"] + [x for xs in project["optional-dependencies"].values() for x in xs]
    }
    mods = source_modules()
    known = set(mods)
    imported = {m.split(".")[0] for name, path in mods.items() for m in imports_of(path, name, known)}
    third_party = {m for m in imported if m not in sys.stdlib_module_names and m != "flowtrack"}
    unknown = third_party - set(DISTRIBUTION_OF)
    assert not unknown, f"imported but not in DISTRIBUTION_OF (declare them in pyproject.toml): {sorted(unknown)}"
    missing = {DISTRIBUTION_OF[m] for m in third_party} - declared
    assert not missing, f"imported but not declared in pyproject.toml: {sorted(missing)}"
