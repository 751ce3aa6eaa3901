"""build_site: a self-contained, offline site whose links resolve."""

from __future__ import annotations

import re
from datetime import UTC, datetime, timedelta, timezone
from pathlib import Path

import pandas as pd
import plotly.graph_objects as go
import pytest

from dashboards.check import page_links
from dashboards.html import Page, build_site

_URL = re.compile(r"https?://", re.IGNORECASE)


def _pages() -> list[Page]:
    a = go.Figure(go.Scatter(x=[1, 2, 3], y=[3, 1, 2]))
    b = go.Figure(go.Bar(x=["x", "y"], y=[1, 2]))
    table = pd.DataFrame({"capture_id": ["c1", "<c2>"], "error": ["missing p3.png", None]})
    return [
        Page("spc", "SPC charts", [a, b], description="Charts & limits"),
        Page("errors", "Errors", tables=[table], description="Captures not inspected"),
    ]


def _build(out: Path, pages=None, **kw) -> list[Path]:
    args = {
        "generated_at": "2026-12-02T01:00:00Z",
        "inspection_version": "0.1.0 (model m1)",
        "date_range": ("2026-12-01", "2026-12-01"),
    }
    args.update(kw)
    return build_site(out, pages or _pages(), **args)


def test_writes_index_pages_plotly_and_css(tmp_path: Path):
    written = _build(tmp_path / "site")
    site = tmp_path / "site"
    assert [p.name for p in written] == ["index.html", "spc.html", "errors.html"]
    assert (site / "plotly.min.js").stat().st_size > 1_000_000
    assert (site / "style.css").is_file() and (site / "site.json").is_file()
    spc = (site / "spc.html").read_text()
    assert spc.count('<script src="plotly.min.js"') == 1
    assert spc.count('class="plotly-graph-div"') == 2
    assert "Plotly.newPlot" in spc and "plotly.js v" not in spc  # library not inlined
    assert '"displaylogo": false' in spc or '"displaylogo":false' in spc


def test_no_external_urls_in_any_page(tmp_path: Path):
    _build(tmp_path)
    for page in tmp_path.glob("*.html"):
        text = page.read_text()
        assert not _URL.search(text), f"{page.name} names a URL: {_URL.search(text)}"
        assert "cdn" not in text.lower()


def test_every_link_resolves_and_index_links_every_page(tmp_path: Path):
    _build(tmp_path)
    index_links = page_links((tmp_path / "index.html").read_text())
    assert {"spc.html", "errors.html", "style.css", "plotly.min.js"} <= set(index_links)
    for page in tmp_path.glob("*.html"):
        for link in page_links(page.read_text()):
            assert (tmp_path / link).is_file(), f"{page.name}: {link} does not resolve"


def test_meta_line_on_every_page_and_values_escaped(tmp_path: Path):
    _build(tmp_path, generated_at=datetime(2026, 12, 2, 2, 0, tzinfo=timezone(timedelta(hours=1))))
    for page in tmp_path.glob("*.html"):
        text = page.read_text()
        assert "generated 2026-12-02T01:00:00Z" in text
        assert "data of 2026-12-01" in text
        assert "inspection 0.1.0 (model m1)" in text
    errors = (tmp_path / "errors.html").read_text()
    assert "&lt;c2&gt;" in errors and "<c2>" not in errors  # table values escaped
    assert "<td>NA</td>" in errors
    assert "Charts &amp; limits" in (tmp_path / "index.html").read_text()


def test_rebuild_replaces_pages_and_removes_stale_ones(tmp_path: Path):
    _build(tmp_path)
    _build(tmp_path, pages=[_pages()[0]], date_range=("2026-12-01", "2026-12-03"))
    assert sorted(p.name for p in tmp_path.glob("*.html")) == ["index.html", "spc.html"]
    assert "data 2026-12-01 to 2026-12-03" in (tmp_path / "spc.html").read_text()


def test_refuses_a_folder_it_did_not_write(tmp_path: Path):
    (tmp_path / "notes.txt").write_text("keep me")
    with pytest.raises(ValueError, match="not empty and holds no site.json"):
        _build(tmp_path)
    assert (tmp_path / "notes.txt").read_text() == "keep me"


@pytest.mark.parametrize(
    ("pages", "kw", "message"),
    [
        ([], {}, "no pages"),
        ([Page("index", "x")], {}, "not 'index'"),
        ([Page("Bad Slug", "x")], {}, "must be 1-64 of"),
        ([Page("a", "x"), Page("a", "y")], {}, "two pages have the slug 'a'"),
        ([Page("a", "x", figures=["not a figure"])], {}, r"figures\[0\] is a str"),
        ([Page("a", "x")], {"generated_at": datetime(2026, 12, 2)}, "timezone-aware"),
    ],
)
def test_bad_pages(tmp_path: Path, pages, kw, message):
    with pytest.raises((ValueError, TypeError), match=message):
        build_site(
            tmp_path,
            pages,
            generated_at=kw.get("generated_at", datetime(2026, 12, 2, tzinfo=UTC)),
            inspection_version="v",
        )
