"""Simulators of inspection stations (pure: arrays and dataclasses out, seeded generators in).

They are the project's test-data source, not the definition of valid input: archive-v1 is.
Writing the simulated data as an archive happens in :mod:`linesight.simulation`.
"""
