"""Rerun recordings of a run: what is written, how it is laid out and drawn, the viewer, diffs."""
