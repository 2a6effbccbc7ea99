"""The command-line tools around a run: the ``flowtrack`` CLI, the bench, optgap, the pytest plugin,
the results page."""
