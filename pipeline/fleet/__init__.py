"""The fleet: every site's results side by side (no Dagster here; defs/fleet.py wires it)."""
