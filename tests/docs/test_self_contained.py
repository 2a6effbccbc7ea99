"""The project stands on its own: nothing in the tree cites material users never have (the team's
reference folder outside the checkout) or a path of the machine it was written on."""

import re
import subprocess

from conftest import ROOT

#: Text files of the tree that a user reads or runs.
SUFFIXES = {".py", ".md", ".toml", ".txt", ".cfg", ".ini", ".xml", ".sh", ""}

#: A reference to the team's folder beside the checkout, or to a build machine's home/work paths.
FORBIDDEN = [
    (
        re.compile(r"\.\./shared\b|\bshared/(method|style|dependency-notes|scenario-format)\b"),
        "the team's reference folder",
    ),
    (re.compile(r"(?<![\w.])/(work|root|home/\w+|Users/\w+|tmp/flowtrack)/"), "a machine path"),
    (re.compile(r"\bpitfalls? \d+", re.IGNORECASE), "a pitfall number of a reference users never see"),
]


def tracked_files():
    out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    for name in out.decode().split("\0"):
        path = ROOT / name
        if name and path.is_file() and (path.suffix in SUFFIXES or path.name == "Makefile"):
            yield path


def offences(text: str):
    for pattern, what in FORBIDDEN:
        for m in pattern.finditer(text):
            yield what, m.group(0)


def test_the_patterns_catch_what_they_are_for():
    # assembled from pieces so that this file itself holds no such reference
    planted = (
        "see " + "../" + "shared/method.md §4.2 and " + "/wo" + "rk/main/sim/x.py, pit" + "fall 15, Pit" + "fall 2"
    )
    assert {w for w, _ in offences(planted)} == {
        "the team's reference folder",
        "a machine path",
        "a pitfall number of a reference users never see",
    }
    assert [w for w, _ in offences("# Pit" + "fall 9: bearing")] == ["a pitfall number of a reference users never see"]
    assert not list(offences("docs/method.md §4.1; a shared 2-core machine; runs/demo/run.rrd"))


def test_no_reference_to_material_outside_the_tree():
    found = []
    for path in tracked_files():
        if path == ROOT / "tests" / "docs" / "test_self_contained.py":
            continue  # this file spells out the patterns
        text = path.read_text(encoding="utf-8", errors="replace")
        for what, hit in offences(text):
            found.append(f"{path.relative_to(ROOT)}: {what}: {hit!r}")
    assert not found, "\n".join(found)
