"""Named planner profiles: ``[planner] profile = "tight"`` (the default) or ``"paper"`` (issue 28).

A profile is a set of ``[planner]`` key values that change together.  ``"tight"`` is every key at
its default: it tracks close to the standoff circle (a 5 m avoidance shell, tracking weight 50, a
40-step horizon) and lets the roll-aware turn guard carry the safety the wider shell gave.
``"paper"`` is the planner as it flew until the tight profile became the default (a 25 m shell,
weight 10, 30 steps, a guard that turns at once): the ablation's reference.  docs/method.md §11.2
has the measurements that chose the values.  A key written in the scenario (or with ``--set``)
wins over its profile; the profile only moves the defaults
(:func:`flowtrack.planner.config.profile_defaults`).
"""

from __future__ import annotations

from enum import Enum


class Profile(Enum):
    """The planner's named profiles (``[planner] profile``)."""

    PAPER = "paper"
    TIGHT = "tight"


#: The ``[planner]`` keys each profile sets, in their TOML units (a key not listed keeps its default).
PROFILE_KEYS: dict[Profile, dict[str, float | int]] = {
    Profile.PAPER: {"avoid_shell_m": 25.0, "weight_track": 10.0, "horizon_max_steps": 30, "turn_guard_roll_s": 0.0},
    Profile.TIGHT: {},
}


def profile_of(value: Profile | str) -> Profile:
    """The profile named ``value``; ValueError naming the known ones otherwise."""
    if isinstance(value, Profile):
        return value
    try:
        return Profile(value)
    except ValueError:
        known = ", ".join(repr(p.value) for p in Profile)
        raise ValueError(f"unknown planner profile {value!r} (known: {known})") from None


def profile_doc() -> str:
    """The key table's words for ``profile``: what each profile sets."""
    parts = []
    for p, keys in PROFILE_KEYS.items():
        sets = ", ".join(f"`{k} = {v:g}`" for k, v in keys.items()) if keys else "every key at its default"
        parts.append(f'`"{p.value}"`: {sets}')
    return (
        "a named set of key values (planner/profiles.py): "
        + "; ".join(parts)
        + ". A key set in the file or by `--set` wins over its profile"
    )
