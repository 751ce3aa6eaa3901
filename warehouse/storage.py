"""The Parquet dataset: slice folders, per-slice locks and the atomic swap.

Layout under the warehouse root::

    parquet/<group>/<key>=<value>/.../<table>.parquet    live slices (hive partitioned)
    parquet/<group>/<key>=<value>/.../_slice.json        the slice's marker (write id, rows)
    _staging/<group>/<slice name>/<write id>/            a slice being written (not live)
    _staging/<group>/<slice name>/<write id>.old/        fallback protocol: the old slice
    _locks/<group>/<slice name>.lock                     one writer per slice (flock)

A slice holds every table of its group, so one rename publishes all of them together.

Commit protocol (one slice; the writer holds the slice's lock throughout):

1. Recover what an earlier, crashed writer of this slice left in ``_staging`` (below).
2. Write every table and then the marker into a fresh staging folder; fsync each file
   and the folder.
3. Publish: when the slice is new, ``rename(staging, live)``. When it exists, exchange
   the two folders atomically (Linux ``renameat2(RENAME_EXCHANGE)``): from that instant
   readers see the new slice and the old one sits at the staging path. Where the file
   system cannot exchange (e.g. NFS), fall back to ``rename(live, <id>.old)`` then
   ``rename(staging, live)``; between the two renames the slice is briefly absent.
4. fsync the parent folder, delete the old slice, remove the staging folder.

Recovery (under the slice's lock, before every write of the slice and in
:meth:`SliceStore.recover`): if the live folder is missing and an ``*.old`` folder exists,
the crash hit the fallback between its two renames: rename ``*.old`` back to live. Then
everything left in the slice's staging folder is garbage (an unfinished new slice, or an
old one already swapped out) and is deleted. A crash at any instant therefore leaves the
old slice or the new one live, never both, never part of one; re-running the write then
replaces it exactly once. Readers glob only ``parquet/``, so they never see staging data.
"""

from __future__ import annotations

import ctypes
import errno
import fcntl
import json
import os
import shutil
import time
import uuid
from collections.abc import Callable, Iterator, Mapping
from contextlib import ExitStack, contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from warehouse.schema import GROUPS, SCHEMA_VERSION, TABLES, SchemaError
from warehouse.versions import utc_now

__all__ = ["SliceStore", "SliceInfo", "SliceLockedError", "MARKER"]

MARKER = "_slice.json"
_MARKER_FORMAT = "linesight-warehouse-slice"
_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


class SliceLockedError(TimeoutError):
    """Another writer holds the slice's lock for longer than the timeout."""


@dataclass(frozen=True)
class SliceInfo:
    """What a write published: the slice, its write id and the rows per table."""

    group: str
    keys: dict[str, str]
    write_id: str
    path: Path
    rows: dict[str, int]
    replaced: bool


def _fsync_path(path: Path, *, directory: bool = False) -> None:
    fd = os.open(path, os.O_RDONLY | (os.O_DIRECTORY if directory else 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _libc_exchange() -> Callable[[bytes, bytes], int] | None:
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int

    def exchange(a: bytes, b: bytes) -> int:
        if fn(_AT_FDCWD, a, _AT_FDCWD, b, _RENAME_EXCHANGE) == 0:
            return 0
        return ctypes.get_errno()

    return exchange


class SliceStore:
    """Slices of the Parquet dataset under ``root``: write (atomically), read, recover.

    Parameters
    ----------
    root : path
        The warehouse root folder.
    exchange : bool, optional
        Use the atomic folder exchange (``None``: when the OS and file system offer it).
        ``False`` forces the two-rename fallback (tests use it to exercise that path).
    on_step : callable, optional
        Called with the name of each commit step (``"staging"``, ``"staged:<table>"``,
        ``"staged"``, ``"live-moved"`` (fallback only), ``"swapped"``, ``"cleaned"``):
        a seam for fault-injection tests.
    lock_timeout_s : float
        How long a writer waits for the slice lock before :class:`SliceLockedError`.
    """

    def __init__(
        self,
        root: str | os.PathLike[str],
        *,
        exchange: bool | None = None,
        on_step: Callable[[str], None] | None = None,
        lock_timeout_s: float = 600.0,
    ) -> None:
        self.root = Path(root).absolute()
        self.parquet_root = self.root / "parquet"
        self.staging_root = self.root / "_staging"
        self.locks_root = self.root / "_locks"
        self._exchange = _libc_exchange() if exchange is not False else None
        self._on_step = on_step
        self.lock_timeout_s = float(lock_timeout_s)

    # ------------------------------------------------------------------ naming

    @staticmethod
    def _check_keys(group: str, keys: Mapping[str, str]) -> dict[str, str]:
        try:
            g = GROUPS[group]
        except KeyError:
            raise KeyError(f"unknown group {group!r}; the groups are {sorted(GROUPS)}") from None
        if set(keys) != set(g.keys):
            raise ValueError(f"group {group!r} slices need keys {list(g.keys)}, got {list(keys)}")
        out = {k: str(keys[k]) for k in g.keys}
        for k, v in out.items():
            if not v or "/" in v or "=" in v or "+" in v or v.startswith(".") or "\x00" in v:
                raise ValueError(f"slice key {k}={v!r} cannot name a folder")
        return out

    def slice_name(self, group: str, keys: Mapping[str, str]) -> str:
        k = self._check_keys(group, keys)
        return "+".join(f"{n}={v}" for n, v in k.items())

    def slice_dir(self, group: str, keys: Mapping[str, str]) -> Path:
        k = self._check_keys(group, keys)
        return self.parquet_root.joinpath(group, *(f"{n}={v}" for n, v in k.items()))

    def table_glob(self, table: str) -> str:
        """The glob of a table's live files (what the DuckDB views read)."""
        g = GROUPS[TABLES[table].group]
        parts = ["*=*"] * len(g.keys)
        return str(self.parquet_root.joinpath(g.name, *parts, f"{table}.parquet"))

    def has_files(self, table: str) -> bool:
        g = GROUPS[TABLES[table].group]
        base = self.parquet_root / g.name
        return (
            next(base.glob("/".join(["*=*"] * len(g.keys) + [f"{table}.parquet"])), None)
            is not None
        )

    def _step(self, name: str) -> None:
        if self._on_step is not None:
            self._on_step(name)

    # ------------------------------------------------------------------ locking

    @contextmanager
    def lock(self, group: str, keys: Mapping[str, str], *, blocking: bool = True) -> Iterator[bool]:
        """Hold the slice's writer lock (``flock``; released by the OS if the holder dies).

        Yields True when held; with ``blocking=False`` yields False at once if another
        writer holds it.
        """
        path = self.locks_root / group / f"{self.slice_name(group, keys)}.lock"
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            deadline = time.monotonic() + self.lock_timeout_s
            while True:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    if not blocking:
                        yield False
                        return
                    if time.monotonic() > deadline:
                        raise SliceLockedError(
                            f"slice {group}/{self.slice_name(group, keys)} is locked by another "
                            f"writer for more than {self.lock_timeout_s:.0f} s ({path})"
                        ) from None
                    time.sleep(0.02)
            try:
                yield True
            finally:
                fcntl.flock(fd, fcntl.LOCK_UN)
        finally:
            os.close(fd)

    # ------------------------------------------------------------------ writing

    def write_slice(
        self,
        group: str,
        keys: Mapping[str, str],
        tables: Mapping[str, pa.Table],
        *,
        meta: Mapping[str, Any] | None = None,
    ) -> SliceInfo:
        """Replace one slice with ``tables`` (every table of the group), atomically.

        Tables must already be validated (:func:`warehouse.schema.validate_table`).
        """
        keys = self._check_keys(group, keys)
        expected = set(GROUPS[group].tables)
        if set(tables) != expected:
            raise SchemaError(
                f"a {group} slice holds exactly the tables {sorted(expected)}, got {sorted(tables)}"
            )
        for name, t in tables.items():
            if not t.schema.equals(TABLES[name].schema, check_metadata=False):
                raise SchemaError(f"{name}: table does not have the pinned schema")
        live = self.slice_dir(group, keys)
        name = self.slice_name(group, keys)
        with self.lock(group, keys):
            self._recover_slice(group, keys)
            write_id = uuid.uuid4().hex
            stage_parent = self.staging_root / group / name
            stage = stage_parent / write_id
            stage.mkdir(parents=True)
            self._step("staging")
            rows: dict[str, int] = {}
            for table_name in GROUPS[group].tables:
                table = tables[table_name]
                path = stage / f"{table_name}.parquet"
                pq.write_table(table, path, compression="zstd", row_group_size=256 * 1024)
                _fsync_path(path)
                rows[table_name] = table.num_rows
                self._step(f"staged:{table_name}")
            marker = {
                "format": _MARKER_FORMAT,
                "schema_version": SCHEMA_VERSION,
                "group": group,
                "keys": keys,
                "write_id": write_id,
                "written_at": utc_now().strftime("%Y-%m-%dT%H:%M:%S.%fZ"),
                "rows": rows,
                "meta": dict(meta or {}),
            }
            (stage / MARKER).write_text(json.dumps(marker, indent=1) + "\n", encoding="utf-8")
            _fsync_path(stage / MARKER)
            _fsync_path(stage, directory=True)
            self._step("staged")
            live.parent.mkdir(parents=True, exist_ok=True)
            replaced = live.exists()
            old = self._publish(stage, live) if replaced else self._publish_new(stage, live)
            _fsync_path(live.parent, directory=True)
            if old is not None:
                shutil.rmtree(old)
            self._remove_if_empty(stage_parent)
            self._step("cleaned")
        return SliceInfo(group, keys, write_id, live, rows, replaced)

    def _publish_new(self, stage: Path, live: Path) -> None:
        os.rename(stage, live)
        self._step("swapped")
        return None

    def _publish(self, stage: Path, live: Path) -> Path:
        """Swap ``stage`` into ``live``; return where the old slice now is."""
        if self._exchange is not None:
            err = self._exchange(os.fsencode(stage), os.fsencode(live))
            if err == 0:
                self._step("swapped")
                return stage
            if err not in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP, errno.ENOTSUP):
                raise OSError(err, f"exchanging {stage} and {live}: {os.strerror(err)}")
            self._exchange = None  # this file system cannot exchange: use the fallback
        old = stage.with_name(stage.name + ".old")
        try:
            os.rename(live, old)
        except OSError as exc:
            if exc.errno == errno.EXDEV:
                raise OSError(
                    exc.errno,
                    f"{self.staging_root} and {self.parquet_root} must be on one file system",
                ) from exc
            raise
        self._step("live-moved")
        os.rename(stage, live)
        self._step("swapped")
        return old

    @staticmethod
    def _remove_if_empty(path: Path) -> None:
        with suppress(OSError):
            path.rmdir()

    # ------------------------------------------------------------------ recovery

    def _recover_slice(self, group: str, keys: Mapping[str, str]) -> list[str]:
        """Clean up after a crashed writer of this slice; the caller holds its lock."""
        stage_parent = self.staging_root / group / self.slice_name(group, keys)
        if not stage_parent.exists():
            return []
        actions: list[str] = []
        live = self.slice_dir(group, keys)
        entries = sorted(stage_parent.iterdir())
        if not live.exists():
            olds = [e for e in entries if e.name.endswith(".old") and (e / MARKER).exists()]
            if olds:
                newest = max(olds, key=lambda p: _read_marker(p).get("written_at", ""))
                live.parent.mkdir(parents=True, exist_ok=True)
                os.rename(newest, live)
                _fsync_path(live.parent, directory=True)
                actions.append(f"restored {live} from {newest.name}")
                entries.remove(newest)
        for e in entries:
            if e.is_dir():
                shutil.rmtree(e)
            else:
                e.unlink()
            actions.append(f"removed {e}")
        self._remove_if_empty(stage_parent)
        return actions

    def recover(self) -> list[str]:
        """Recover every slice a crashed writer left behind (skips slices being written).

        Returns a description of each action taken.
        """
        actions: list[str] = []
        if not self.staging_root.exists():
            return actions
        for gdir in sorted(p for p in self.staging_root.iterdir() if p.is_dir()):
            if gdir.name not in GROUPS:
                continue
            for sdir in sorted(p for p in gdir.iterdir() if p.is_dir()):
                keys = dict(part.split("=", 1) for part in sdir.name.split("+"))
                with self.lock(gdir.name, keys, blocking=False) as held:
                    if held:
                        actions += self._recover_slice(gdir.name, keys)
        return actions

    # ------------------------------------------------------------------ reading

    def read_slice(
        self, group: str, keys: Mapping[str, str]
    ) -> tuple[dict[str, Any], dict[str, pa.Table]] | None:
        """The marker and tables of one live slice, read from one folder snapshot.

        Every file is opened through one handle on the slice folder before any is read,
        so a concurrent swap cannot mix two versions of the slice. Returns None when the
        slice does not exist.
        """
        live = self.slice_dir(group, keys)
        names = (MARKER, *(f"{t}.parquet" for t in GROUPS[group].tables))
        for _attempt in range(5):
            try:
                dfd = os.open(live, os.O_RDONLY | os.O_DIRECTORY)
            except FileNotFoundError:
                return None
            try:
                with ExitStack() as stack:
                    try:
                        files = [
                            stack.enter_context(
                                os.fdopen(os.open(n, os.O_RDONLY, dir_fd=dfd), "rb")
                            )
                            for n in names
                        ]
                    except FileNotFoundError:
                        continue  # swapped and cleaned up while opening: read again
                    marker = json.loads(files[0].read())
                    tables = {
                        t: pq.read_table(fh).cast(TABLES[t].schema)
                        for t, fh in zip(GROUPS[group].tables, files[1:], strict=True)
                    }
                    return marker, tables
            finally:
                os.close(dfd)
        raise OSError(f"slice {live} kept changing while being read")

    def iter_slices(self, group: str) -> Iterator[dict[str, Any]]:
        """The markers of every live slice of ``group`` (keys, write id, rows, meta)."""
        g = GROUPS[group]
        base = self.parquet_root / group
        if not base.exists():
            return
        pattern = "/".join(["*=*"] * len(g.keys) + [MARKER])
        for path in sorted(base.glob(pattern)):
            try:
                yield _read_marker(path.parent)
            except FileNotFoundError:
                continue  # swapped away while listing


def _read_marker(folder: Path) -> dict[str, Any]:
    data = json.loads((folder / MARKER).read_text(encoding="utf-8"))
    if data.get("format") != _MARKER_FORMAT:
        raise ValueError(f"{folder / MARKER} is not a linesight warehouse slice marker")
    return data
