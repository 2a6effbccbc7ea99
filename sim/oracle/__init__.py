"""The oracle: a clairvoyant offline bound on what the planner could have achieved.

With perfect knowledge of the true target and obstacle motion (pop-ups included) the best path
of the scenario's point-mass UAV is solved for with CasADi + IPOPT, then replayed at the vehicle
tick and checked independently (docs/method.md §11).

- ``nlp``: the multiple-shooting problem and the smooth clearance lower bounds (owns casadi);
- ``guess``: start guesses (flown path, pushed-out loiter circle and its pursuit);
- ``replay``: the independent replay and path checks;
- ``core``: one scenario's oracle (``solve_oracle``);
- ``command``: ``flowtrack oracle``, the score table, the cached ``oracle_standoff_rms``.
"""
