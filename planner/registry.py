"""Planners by name: the kinds flowtrack ships, the ``flowtrack.planners`` entry points, and
``"package.module:Class"``; each resolved to a class that satisfies the planner interface.

A kind resolves, in this order, to

1. a planner flowtrack ships (:data:`PLANNER_KINDS`);
2. an installed entry point of the group :data:`ENTRY_POINT_GROUP` of that name (a package
   declares ``[project.entry-points."flowtrack.planners"] my-planner = "my_pkg.mod:MyPlanner"``);
3. ``"package.module:Class"``: a class importable from the Python path.

A planner may declare keys of its own in the ``[planner]`` table: a frozen dataclass ``Options``
on the class whose fields are made with :func:`flowtrack.planner.config_keys.key`, exactly as
the blocks of :mod:`flowtrack.planner.config` declare theirs.  The scenario loader validates
them from that metadata and the planner is built with ``options=`` an instance of it.

Every failure is a :class:`PlannerKindError` whose message is one line.
"""

from __future__ import annotations

import dataclasses
import difflib
import importlib
import inspect
from dataclasses import dataclass
from importlib import metadata
from typing import Any, Mapping

from flowtrack.planner.config import PLANNER_KEYS
from flowtrack.planner.config_keys import KeyField

ENTRY_POINT_GROUP = "flowtrack.planners"

#: The planners flowtrack ships, by kind: "module:Class" (imported when first built).
PLANNER_KINDS: dict[str, str] = {
    "lgvf-ifds": "flowtrack.planner.lgvf_ifds:LgvfIfdsPlanner",
    "lgvf-apf": "flowtrack.planner.baselines.lgvf_apf:LgvfApfPlanner",
    "l1-avoid": "flowtrack.planner.baselines.l1_avoid:L1AvoidPlanner",
}
DEFAULT_KIND = "lgvf-ifds"
_UPDATE_ARGS = ("time_s", "uav", "target_fix", "obstacle_fixes")


class PlannerKindError(ValueError):
    """A planner kind that cannot be flown; the message is one line meant for the user."""

    def __init__(self, message: str):
        message = " ".join(str(message).split())
        super().__init__(message)
        self.message = message


@dataclass(frozen=True, slots=True)
class PlannerKind:
    """One resolved kind: its name, where it comes from (``"flowtrack"``, ``"entry point"``,
    ``"path"``), its ``module:Class`` target, the class and its own ``[planner]`` keys."""

    name: str
    origin: str
    target: str
    cls: type
    keys: Mapping[str, KeyField]

    def options(self, values: Mapping[str, Any]) -> Any:
        """The planner's ``Options`` from its own keys' TOML values (None: it declares none)."""
        options_cls = getattr(self.cls, "Options", None)
        if options_cls is None:
            return None
        return options_cls(
            **{kf.field: kf.field_value(values[name]) for name, kf in self.keys.items() if name in values}
        )

    @property
    def summary(self) -> str:
        """The first line of the class's docstring ('' without one)."""
        doc = inspect.getdoc(self.cls) or ""
        return doc.splitlines()[0] if doc else ""


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def builtin_kinds() -> dict[str, str]:
    return dict(PLANNER_KINDS)


def entry_point_kinds() -> dict[str, metadata.EntryPoint]:
    """The installed ``flowtrack.planners`` entry points by name (a shipped kind's name wins)."""
    return {ep.name: ep for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)}


def known_kinds() -> list[str]:
    """Every kind that can be given by name: the shipped ones, then the entry points."""
    shipped = builtin_kinds()
    return list(shipped) + sorted(k for k in entry_point_kinds() if k not in shipped)


def _load(kind: str, target: str) -> type:
    module_name, sep, attr = target.partition(":")
    if not sep or not module_name or not attr:
        raise PlannerKindError(f'planner kind "{kind}": "{target}" is not "package.module:Class"')
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:  # its own message, shortened to one line
        raise PlannerKindError(f'planner kind "{kind}": cannot import {module_name}: {_one_line(exc)}') from None
    obj: Any = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise PlannerKindError(f'planner kind "{kind}": module {module_name} has no attribute {attr!r}')
        obj = getattr(obj, part)
    return obj


def check_class(kind: str, cls: Any) -> None:
    """Refuse what cannot be a :class:`~flowtrack.planner.interface.GuidancePlanner` class: it is
    built as ``cls(config, limits, obstacles[, options=...])`` and called as
    ``planner.update(time_s, uav, target_fix, obstacle_fixes)``."""
    where = f'planner kind "{kind}"'
    if not isinstance(cls, type):
        raise PlannerKindError(
            f"{where}: {getattr(cls, '__qualname__', type(cls).__name__)} is a {type(cls).__name__}, not a class"
        )
    name = f"{cls.__module__}.{cls.__qualname__}"
    update = getattr(cls, "update", None)
    if not callable(update):
        raise PlannerKindError(
            f"{where}: {name} does not satisfy GuidancePlanner: it has no update({', '.join(_UPDATE_ARGS)}) method"
        )
    try:
        signature = inspect.signature(update)
        signature.bind(None, 0.0, None, None, {})
    except (TypeError, ValueError):
        raise PlannerKindError(
            f"{where}: {name} does not satisfy GuidancePlanner: update must take (self, {', '.join(_UPDATE_ARGS)})"
        ) from None
    options = getattr(cls, "Options", None)
    try:
        if options is None:
            inspect.signature(cls).bind(None, None, ())
        else:
            inspect.signature(cls).bind(None, None, (), options=None)
    except (TypeError, ValueError):
        need = "(config, limits, obstacles" + (", options=...)" if options is not None else ")")
        raise PlannerKindError(
            f"{where}: {name} does not satisfy GuidancePlanner: it must be built as {name}{need}"
        ) from None


def own_keys(kind: str, cls: type) -> dict[str, KeyField]:
    """The ``[planner]`` keys ``cls.Options`` declares (TOML name → field)."""
    options = getattr(cls, "Options", None)
    if options is None:
        return {}
    where = f'planner kind "{kind}"'
    if not dataclasses.is_dataclass(options):
        raise PlannerKindError(
            f"{where}: {cls.__qualname__}.Options must be a dataclass of flowtrack.planner.config_keys.key fields"
        )
    out: dict[str, KeyField] = {}
    for f in dataclasses.fields(options):
        spec = f.metadata.get("key")
        if spec is None or spec.name is None:
            raise PlannerKindError(
                f"{where}: {cls.__qualname__}.Options.{f.name} is not declared with "
                f"flowtrack.planner.config_keys.key(NAME, ...)"
            )
        if spec.name in PLANNER_KEYS or spec.name == "kind":
            raise PlannerKindError(f"{where}: its key {spec.name!r} is already a [planner] key of flowtrack")
        out[spec.name] = KeyField("options", f.name, spec, f.default)
    return out


def resolve(kind: str) -> PlannerKind:
    """The planner ``kind`` resolved, imported and checked (:class:`PlannerKindError` otherwise)."""
    shipped = builtin_kinds()
    if kind in shipped:
        origin, target = "flowtrack", shipped[kind]
        cls = _load(kind, target)
    else:
        eps = entry_point_kinds()
        if kind in eps:
            origin, target = "entry point", eps[kind].value
            try:
                cls = eps[kind].load()
            except Exception as exc:
                raise PlannerKindError(
                    f'planner kind "{kind}" (entry point {target}): cannot load: {_one_line(exc)}'
                ) from None
        elif ":" in kind:
            origin, target = "path", kind
            cls = _load(kind, target)
        else:
            known = known_kinds()
            match = difflib.get_close_matches(kind, known, n=1, cutoff=0.6)
            hint = f'; did you mean "{match[0]}"?' if match else ""
            raise PlannerKindError(
                f'unknown planner kind "{kind}"{hint} (installed: {", ".join(known)}; or give "package.module:Class")'
            )
    check_class(kind, cls)
    return PlannerKind(kind, origin, target, cls, own_keys(kind, cls))
