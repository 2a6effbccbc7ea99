"""One run of the closed loop: the loop, its results and metrics, what it writes to disk."""
