"""dashboards.check without a browser: links, bad folders, exit codes."""

from __future__ import annotations

from pathlib import Path

import pytest

from dashboards.check import BrowserError, broken_links, check_site, main, page_links


def test_page_links_in_document_order():
    html = '<link href="style.css"><script src="plotly.min.js"></script><a href="spc.html#top">x</a><a>no</a>'
    assert page_links(html) == ["style.css", "plotly.min.js", "spc.html#top"]


def testbroken_links_found_and_anchors_ignored(tmp_path: Path):
    (tmp_path / "spc.html").write_text("ok")
    page = tmp_path / "index.html"
    page.write_text(
        '<a href="spc.html#x">a</a><a href="#top">b</a><a href="gone.html">c</a>'
        '<a href="../outside.html">d</a><a href="https://example.invalid/">e</a>'
    )
    (tmp_path.parent / "outside.html").write_text("not part of the site")
    broken = broken_links(page, tmp_path)
    assert broken == [
        "gone.html",
        "../outside.html",
        "https://example.invalid/ (not a file of the site)",
    ]


def test_cannot_run_is_exit_status_2(tmp_path: Path, capsys):
    assert main([str(tmp_path / "missing")]) == 2
    assert "not a folder" in capsys.readouterr().err
    assert main([str(tmp_path)]) == 2  # no *.html
    assert "no *.html page" in capsys.readouterr().err
    (tmp_path / "index.html").write_text("<html></html>")
    assert main([str(tmp_path), "--chromium", str(tmp_path / "no-such-browser")]) == 2
    assert "cannot start" in capsys.readouterr().err


def test_bad_browser_is_a_browser_error(tmp_path: Path):
    (tmp_path / "index.html").write_text("<html></html>")
    with pytest.raises(BrowserError, match="cannot start"):
        check_site(tmp_path, chromium=str(tmp_path / "no-such-browser"))
