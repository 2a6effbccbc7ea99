"""The README's copy-paste commands: each `.venv/bin/flowtrack ...` line in its ``sh`` blocks
parses as the CLI takes it, its scenario and overrides load, and no argument would glob in zsh
(an unquoted ``[`` or ``*`` outside a path)."""

import re
import shlex

import pytest
from conftest import ROOT

from flowtrack.sim.scenario.loader import load_scenario
from flowtrack.sim.scenario.overrides import parse_set_items
from flowtrack.sim.scenario.paths import DEFAULT_SCENARIO, resolve_scenario
from flowtrack.sim.tools.cli import build_parser

README = (ROOT / "README.md").read_text(encoding="utf-8")


def sh_lines():
    for block in re.findall(r"```sh\n(.*?)```", README, flags=re.S):
        for line in block.splitlines():
            code = line.split(" #")[0].strip()
            if code.startswith(".venv/bin/flowtrack "):
                yield code


LINES = list(sh_lines())


def test_there_are_copy_paste_commands():
    assert len(LINES) >= 2


def zsh_globs(line: str) -> list[str]:
    """Unquoted words of ``line`` that zsh would try to expand as a glob."""
    bad = []
    for word in re.findall(r"""(?:'[^']*'|"[^"]*"|[^\s'"])+""", line):
        unquoted = re.sub(r"""'[^']*'|"[^"]*\"""", "", word)
        if "[" in unquoted or ("*" in unquoted and "/" not in word):
            bad.append(word)
    return bad


def test_the_glob_check_catches_an_unquoted_bracket():
    assert zsh_globs("flowtrack run --set obstacles[2].radius_m=60") == ["obstacles[2].radius_m=60"]
    assert zsh_globs("flowtrack run --set 'obstacles[2].radius_m=60'") == []


@pytest.mark.parametrize("line", LINES)
def test_readme_command_parses_and_loads(line):
    assert not zsh_globs(line), f"zsh would glob: {zsh_globs(line)}"
    args = build_parser().parse_args(shlex.split(line)[1:])
    if args.command == "run":
        path = resolve_scenario(args.scenario) if args.scenario else DEFAULT_SCENARIO
        load_scenario(path, overrides=parse_set_items(args.set), model=args.model, seed=args.seed)
