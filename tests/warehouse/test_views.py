"""DuckDB views: pinned columns when empty, refreshed on the first write, rebuilt from Parquet."""

from __future__ import annotations

import shutil

import duckdb

from warehouse import TABLES, Warehouse


def _describe(con, view):
    return [(r[0], r[1]) for r in con.execute(f'DESCRIBE "{view}"').fetchall()]


def _write_one(wh, make, v1):
    wh.write_inspection_slice(
        "2026-12-01",
        "paint-01",
        v1,
        make.run(),
        [make.paint("BMP-1-1", (1.0, 2.0))],
        [make.decision("BMP-1-1", "NOK", 1)],
    )


def test_empty_views_have_the_columns_and_types_of_the_file_views(tmp_path, make, v1):
    empty = Warehouse(tmp_path / "empty")
    empty.rebuild_views()
    full = Warehouse(tmp_path / "full")
    _write_one(full, make, v1)
    full.write_spc(
        "paint-01",
        v1,
        "p",
        [
            {
                "series": "all",
                "point": 1,
                "statistic": 0.1,
                "center": 0.1,
                "rules": [],
                "phase": 1,
                "excluded": False,
            }
        ],
    )
    full.rebuild_views()
    with (
        duckdb.connect(str(empty.db_path), read_only=True) as e,
        duckdb.connect(str(full.db_path), read_only=True) as f,
    ):
        for view in ("records", "decisions", "runs", "errors", "spc_points"):
            assert _describe(e, view) == _describe(f, view), view
        for table in TABLES:
            assert e.execute(f'SELECT count(*) FROM "{table}"').fetchone() == (0,)


def test_queries_see_a_table_that_gets_its_first_file_later(wh, make, v1):
    assert wh.query("p_series").empty  # connection opened while nothing exists
    _write_one(wh, make, v1)
    assert wh.query("p_series")["n"].tolist() == [1]


def test_first_write_refreshes_an_existing_duckdb_file(wh, make, v1):
    wh.rebuild_views()
    _write_one(wh, make, v1)
    with duckdb.connect(str(wh.db_path), read_only=True) as con:
        assert con.execute('SELECT count(*) FROM "records"').fetchone() == (1,)
        assert con.execute('SELECT version FROM "latest_versions"').fetchone() == (v1.short_hash,)


def test_the_duckdb_file_is_rebuilt_from_the_parquet_dataset(tmp_path, make, v1):
    wh = Warehouse(tmp_path / "wh")
    _write_one(wh, make, v1)
    wh.write_captures("2026-12-01", "paint-01", [])
    first = wh.rebuild_views()
    wh.db_path.unlink()
    moved = tmp_path / "moved"
    shutil.copytree(wh.root, moved)  # also survives moving the whole warehouse folder
    again = Warehouse(moved).rebuild_views()
    assert first["slices"] == again["slices"] == 2
    with duckdb.connect(again["db_path"], read_only=True) as con:
        assert con.execute('SELECT count(*) FROM "records"').fetchone() == (1,)
        assert con.execute('SELECT root FROM "_meta"').fetchone() == (str(moved),)
        grp = sorted(r[0] for r in con.execute('SELECT grp FROM "slices"').fetchall())
        assert grp == ["captures", "inspection"]
