"""The Python example of docs/api.md runs as it is written and prints what it says."""

import re

from conftest import ROOT

PAGE = ROOT / "docs" / "api.md"


def test_the_api_page_example_runs(capsys):
    blocks = re.findall(r"```python\n(.*?)```", PAGE.read_text(encoding="utf-8"), flags=re.S)
    assert len(blocks) == 1
    exec(compile(blocks[0], str(PAGE), "exec"), {})
    termination, standoff, height = capsys.readouterr().out.split()
    assert termination == "completed" and 0.0 < float(standoff) < 20.0 and 0.0 < float(height) < 20.0


def test_import_flowtrack_gives_the_public_api_without_the_simulator():
    import subprocess
    import sys

    code = (
        "import sys, flowtrack\n"
        "assert not any(m.startswith('flowtrack.sim') for m in sys.modules), 'import flowtrack imported sim'\n"
        "from flowtrack.sim.run.loop import run_scenario\n"
        "from flowtrack.sim.run.results import RunResult\n"
        "from flowtrack.planner.interface import build_planner\n"
        "assert flowtrack.run_scenario is run_scenario and flowtrack.RunResult is RunResult\n"
        "assert flowtrack.build_planner is build_planner\n"
        "assert all(getattr(flowtrack, n) is not None for n in flowtrack.__all__)\n"
        "assert set(flowtrack.__all__) <= set(dir(flowtrack))\n"
        "try:\n    flowtrack.nope\nexcept AttributeError as e:\n    print(e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd="/")
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "module 'flowtrack' has no attribute 'nope'"
