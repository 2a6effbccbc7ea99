"""Finding failures: search a family for bad encounters (falsify), shrink a failing file (shrink),
triage across fidelities (triage), measure flakiness (flaky), diff two runs in one recording
(diff_recording).  docs/search.md describes the commands."""
