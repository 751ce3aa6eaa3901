"""linesight's Dagster pipeline: partitions, resources, assets, checks, jobs, schedule, sensor.

The definitions are in :mod:`pipelines.definitions` (``dagster dev -m pipelines.definitions``);
see ``docs/pipeline.md``.
"""
