"""The EnergyPlus virtual site: a single-zone office with an AHU-VAV, stepped from Python.

- `simulate.simulate_site(...)`: baseline + excitation -> BMS trend logs + report.
- `simulate.run_closed_loop(controller, ...)`: the testbed for any `ahu.Controller`.
- `engine.ZoneEngine`: EnergyPlus as reset()/step() (the model in building/office.idf).
No Dagster here: pipeline/defs/virtual_site.py wraps it.
"""
