"""Slow, independent references of the planner's kernels, used only by the tests."""
