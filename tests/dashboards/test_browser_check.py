"""The written site in real headless Chromium: loads, no console errors, charts render.

Skipped when no Chromium is installed (CI installs Debian's ``chromium`` in ``.ci/run``).
Screenshots are kept in ``build/artifacts/dashboards/`` of the repository.
"""

from __future__ import annotations

from pathlib import Path

import plotly.graph_objects as go
import pytest

from dashboards.check import check_site, find_chromium
from dashboards.demo import build_demo_site, demo_module_mesh
from dashboards.html import Page, build_site

pytest.importorskip("websockets", reason="the browser check needs the websockets package")
pytestmark = pytest.mark.skipif(
    find_chromium() is None, reason="no Chromium on PATH (install Debian's chromium package)"
)

ARTIFACTS = Path(__file__).resolve().parents[2] / "build" / "artifacts" / "dashboards"


def _small_site(out: Path) -> None:
    v, f, _, _ = demo_module_mesh()
    flat = go.Figure(go.Scatter(x=[1, 2, 3], y=[2, 1, 3], mode="lines+markers"))
    solid = go.Figure(go.Mesh3d(x=v[:, 0], y=v[:, 1], z=v[:, 2], i=f[:, 0], j=f[:, 1], k=f[:, 2]))
    build_site(
        out,
        [Page("charts", "Charts", [flat, solid])],
        generated_at="2026-12-02T01:00:00Z",
        inspection_version="test",
    )


def test_small_site_renders_2d_and_webgl(tmp_path: Path):
    _small_site(tmp_path / "site")
    report = check_site(tmp_path / "site", screenshot=ARTIFACTS / "small-site.png", timeout_s=60)
    assert report.ok, report.summary()
    charts = next(p for p in report.pages if p.path.name == "charts.html")
    assert charts.charts == 2
    shot = ARTIFACTS / "small-site-charts.png"
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_check_catches_console_errors_missing_plotly_and_external_urls(tmp_path: Path):
    _small_site(tmp_path)
    page = tmp_path / "charts.html"
    text = page.read_text()
    page.write_text(
        text.replace("</body>", '<script>console.error("broken on purpose")</script></body>')
    )
    (tmp_path / "extra.html").write_text(
        '<!DOCTYPE html><html><head><title>x</title><script src="missing.js"></script></head>'
        '<body><img src="https://example.invalid/logo.png"><div class="plotly-graph-div"></div></body></html>'
    )
    report = check_site(tmp_path, timeout_s=20)
    by_name = {p.path.name: p for p in report.pages}
    assert not report.ok
    assert by_name["index.html"].ok
    assert any("broken on purpose" in m for m in by_name["charts.html"].console_errors)
    extra = by_name["extra.html"]
    assert not extra.loaded  # plotly.js is not there
    assert extra.external_requests == ("https://example.invalid/logo.png",)
    assert "missing.js" in extra.broken_links
    assert any("failed to load" in m or "ERR_FILE_NOT_FOUND" in m for m in extra.console_errors)


@pytest.mark.slow
def test_demo_site_in_browser(tmp_path: Path):
    build_demo_site(tmp_path / "site", seed=0, generated_at="2026-12-02T01:00:00Z")
    report = check_site(tmp_path / "site", screenshot=ARTIFACTS / "demo-site.png", timeout_s=90)
    assert report.ok, report.summary()
    assert [p.path.name for p in report.pages][0] == "index.html"
    assert sum(p.charts for p in report.pages) >= 14
    assert all(p.screenshot and p.screenshot.stat().st_size > 10_000 for p in report.pages)
    assert len(report.pages) == 7
