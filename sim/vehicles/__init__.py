"""Vehicle models: the :class:`~.base.Vehicle` contract, the point mass, the JSBSim adapter (the
one module that imports ``jsbsim``), the autopilot that flies a JSBSim aircraft, each aircraft's
data, and the envelope and trim tools.
"""
