"""Named planner profiles: ``[planner] profile = "paper"`` or ``"tight"`` (issue 28).

A profile is a set of ``[planner]`` key values that change together: ``"paper"`` is the planner
as it always flew (every key at its default), ``"tight"`` tracks closer to the standoff circle
and lets a roll-aware turn guard carry the safety the wider avoidance shell gave (docs/method.md
§11.2–11.4 have the measurements that chose its values).  A key written in the scenario (or with
``--set``) wins over its profile; the profile only moves the defaults
(:func:`flowtrack.planner.config.profile_defaults`).
"""

from __future__ import annotations

from enum import Enum


class Profile(Enum):
    """The planner's named profiles (``[planner] profile``)."""

    PAPER = "paper"
    TIGHT = "tight"


#: The ``[planner]`` keys each profile sets, in their TOML units (a key not listed keeps its default).
PROFILE_KEYS: dict[Profile, dict[str, float | int | bool]] = {
    Profile.PAPER: {},
    Profile.TIGHT: {
        "avoid_shell_m": 5.0,
        "weight_track": 50.0,
        "horizon_max_steps": 40,
        "turn_guard_roll_s": 1.5,
        "moving_margin_m": 10.0,
        "turn_guard_holds_coefficients": True,
        "horizon_reach_m": 5.0,
        "turn_radius_margin_m": 6.0,
    },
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


def toml_text(value: float | int | bool) -> str:
    """``value`` as TOML writes it."""
    return str(value).lower() if isinstance(value, bool) else f"{value:g}"


def profile_doc() -> str:
    """The key table's words for ``profile``: what each profile sets."""
    parts = []
    for p, keys in PROFILE_KEYS.items():
        sets = ", ".join(f"`{k} = {toml_text(v)}`" for k, v in keys.items()) if keys else "every key at its default"
        parts.append(f'`"{p.value}"`: {sets}')
    return (
        "a named set of key values (planner/profiles.py): "
        + "; ".join(parts)
        + ". A key set in the file or by `--set` wins over its profile"
    )
