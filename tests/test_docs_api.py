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
