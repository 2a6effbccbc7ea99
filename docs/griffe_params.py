"""A griffe extension for the API pages (mkdocs.yml). flowtrack's docstrings write a parameter or
attribute as ``name : what it is`` under a numpy-style ``Parameters`` or ``Attributes`` heading,
with no type (the signature has the types): the numpy parser would read the text after the colon
as a type, so each such line becomes ``name`` followed by its text as the description. Their
Sphinx roles (``:class:`~flowtrack.sim.run.results.RunResult```) become code spans (``RunResult``)."""

from __future__ import annotations

import re

import griffe

_SECTIONS = {"Parameters", "Attributes", "Other Parameters"}
_ITEM = re.compile(r"^(\s*)([\w*][\w*, ]*?) : (.+)$")
_ROLE = re.compile(r":(?:py:)?[a-z]+:`(~?)([^`]+)`")


def plain_roles(text: str) -> str:
    """``text`` with each Sphinx role a code span: ``~`` keeps the last dotted part only."""
    return _ROLE.sub(lambda m: "`" + (m.group(2).rsplit(".", 1)[-1] if m.group(1) else m.group(2)) + "`", text)


def plain_items(text: str) -> str:
    """``text`` with every ``name : description`` line of a parameter section split in two."""
    lines, out, section = text.splitlines(), [], False
    for i, line in enumerate(lines):
        if i + 1 < len(lines) and set(lines[i + 1].strip()) == {"-"}:
            section = line.strip() in _SECTIONS
        m = _ITEM.match(line) if section else None
        out += [m.group(1) + m.group(2), m.group(1) + "    " + m.group(3)] if m else [line]
    return "\n".join(out)


class PlainParameters(griffe.Extension):
    """Rewrites each object's docstring with :func:`plain_items` and :func:`plain_roles` before
    it is parsed."""

    def on_instance(self, *, obj: griffe.Object, **kwargs) -> None:
        if obj.docstring is not None:
            obj.docstring.value = plain_roles(plain_items(obj.docstring.value))
