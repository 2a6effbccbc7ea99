"""Baseline planners shipped with flowtrack, so the paper's method has something to beat
(docs/method.md §12):

- :mod:`~flowtrack.planner.baselines.lgvf_apf`: ``lgvf-apf``, the same LGVF with an
  artificial-potential-field repulsion from each known obstacle's surrogate;
- :mod:`~flowtrack.planner.baselines.l1_avoid`: ``l1-avoid``, an L1 loiter follower with a
  "climb over, else turn away" look-ahead rule, as autopilots fly it.

Both see what the planner interface gives (fixes, the UAV's own state, the known obstacles),
track the target with the same EKF as LGVF-IFDS and respect the same UAV limits;
:mod:`~flowtrack.planner.baselines.common` holds what they share.
"""
