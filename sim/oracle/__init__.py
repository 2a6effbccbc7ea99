"""The oracle: a clairvoyant offline bound on what the planner could have achieved."""
