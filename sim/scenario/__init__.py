"""Scenario files: the TOML schema, its types, overrides, paths and the encounter generator."""
