"""Finding failures: search a family for bad encounters (falsify), shrink a failing file (shrink),
triage across fidelities (triage), measure flakiness (flaky), pick and fly again the pairs of
two runs to diff in one recording (diff_flights; the recording itself is
flowtrack.sim.recording.diff).  docs/search.md describes the commands."""
