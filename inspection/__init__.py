"""Pure inspection cores: arrays in, arrays and dataclasses out.

Nothing here reads files, databases, environment variables or clocks, except the
edge package :mod:`inspection.io`, which reads and writes capture archives.
"""
