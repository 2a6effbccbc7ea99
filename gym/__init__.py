"""flowtrack as a Gymnasium environment (``pip install flowtrack[gym]``).

``import flowtrack.gym`` registers

- ``flowtrack/Track-v0``: the scenario flown point-mass (``model="point-mass"``);
- ``flowtrack/Track6dof-v0``: the same in 6-DOF JSBSim (``model="aerosonde"`` unless given);

and ``gymnasium.make("flowtrack/Track-v0", scenario="tower-and-dome")`` builds one from a scenario
file or a bundled name.  One step is one planning cycle; the observation, action, reward and
termination are documented in :mod:`flowtrack.gym.env`.
"""

from __future__ import annotations

import gymnasium

from flowtrack.gym.env import TrackEnv

__all__ = ["TrackEnv"]

for _id, _model in (("flowtrack/Track-v0", "point-mass"), ("flowtrack/Track6dof-v0", "aerosonde")):
    if _id not in gymnasium.registry:
        gymnasium.register(
            id=_id, entry_point="flowtrack.gym.env:TrackEnv", kwargs={"model": _model}, disable_env_checker=False
        )
