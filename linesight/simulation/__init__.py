"""Drivers that write simulated archives (archive-v1) from :mod:`inspection.simulate`."""
