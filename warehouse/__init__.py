"""linesight's warehouse: a hive-partitioned Parquet dataset (the durable record) with
DuckDB views over it.

- :class:`Warehouse` writes slices (idempotent, atomic, one writer per slice), reads them
  back (records-v1 dicts, labels.json dicts, DataFrames) and runs the named queries.
- :mod:`warehouse.schema` pins every table; :mod:`warehouse.sql` holds every SQL statement;
  :mod:`warehouse.storage` is the slice layout and the atomic-swap protocol.

See ``docs/warehouse.md``.
"""

from warehouse.convert import capture_row
from warehouse.schema import GROUPS, TABLES, SchemaError
from warehouse.sql import QUERIES
from warehouse.storage import SliceInfo, SliceLockedError
from warehouse.versions import InspectionVersion, Run
from warehouse.warehouse import DEFAULT_ROOT, Warehouse

__all__ = [
    "Warehouse",
    "InspectionVersion",
    "Run",
    "SliceInfo",
    "SliceLockedError",
    "SchemaError",
    "capture_row",
    "GROUPS",
    "TABLES",
    "QUERIES",
    "DEFAULT_ROOT",
]
