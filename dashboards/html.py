"""Write dashboard pages as a self-contained static site (the one writing step).

The site works offline: plotly.js is written once beside the pages as ``plotly.min.js``
and every page loads it with a relative ``<script src>``; nothing names a URL outside
the site. Layout::

    OUT_DIR/
      index.html        overview: one card per page, linking it
      <slug>.html       one page per :class:`Page`
      plotly.min.js     plotly.js of the installed plotly package
      style.css
      site.json         what was written (pages, generation time, versions)

Open ``index.html`` in any browser; no server is needed.
"""

from __future__ import annotations

import html
import json
import os
import re
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import pandas as pd
import plotly
import plotly.graph_objects as go
import plotly.io as pio
import plotly.offline

__all__ = ["PLOTLY_CONFIG", "Page", "build_site", "render_index", "render_page"]

PLOTLY_CONFIG = {
    "displaylogo": False,  # the logo links to plotly's website
    "responsive": True,
    "scrollZoom": False,
    "toImageButtonOptions": {"format": "png", "scale": 2},
}
"""plotly.js config of every figure on the site."""

SITE_MARKER = "site.json"
GENERATOR = "linesight.dashboards"

_SLUG = re.compile(r"^[a-z0-9][a-z0-9_-]{0,63}$")

_CSS = """\
:root { --ink: #1f2933; --muted: #52606d; --line: #d9e2ec; --accent: #0072b2; --bg: #f5f7fa; }
* { box-sizing: border-box; }
body { margin: 0; font-family: "DejaVu Sans", Helvetica, Arial, sans-serif; color: var(--ink);
       background: var(--bg); font-size: 14px; line-height: 1.45; }
header { background: #102a43; color: white; padding: 12px 24px; }
header h1 { margin: 0; font-size: 20px; font-weight: 600; }
header .site { color: #bcccdc; font-size: 12px; text-transform: uppercase; letter-spacing: .05em; }
nav { background: white; border-bottom: 1px solid var(--line); padding: 8px 24px; }
nav a { color: var(--accent); text-decoration: none; margin-right: 18px; }
nav a.current { font-weight: 600; color: var(--ink); }
.meta { color: var(--muted); font-size: 12px; padding: 8px 24px 0; }
main { padding: 8px 24px 32px; max-width: 1500px; }
.description { max-width: 70em; }
.figure { background: white; border: 1px solid var(--line); border-radius: 4px;
          margin: 16px 0; padding: 8px; }
.cards { display: grid; grid-template-columns: repeat(auto-fill, minmax(300px, 1fr)); gap: 16px;
         margin-top: 16px; }
.card { background: white; border: 1px solid var(--line); border-radius: 4px; padding: 16px; }
.card h2 { margin: 0 0 6px; font-size: 16px; }
.card a { color: var(--accent); text-decoration: none; }
.card p { margin: 0; color: var(--muted); }
table.data-table { border-collapse: collapse; background: white; margin: 16px 0; }
table.data-table th, table.data-table td { border: 1px solid var(--line); padding: 4px 8px; }
table.data-table th { background: #e4e7eb; text-align: left; }
footer { color: var(--muted); font-size: 12px; padding: 0 24px 24px; }
"""


@dataclass(frozen=True)
class Page:
    """One page of the site.

    Attributes
    ----------
    slug : str
        File name without ``.html``: lower-case letters, digits, ``-`` and ``_``;
        not ``index``.
    title : str
        Page title (also the link text on the overview).
    figures : sequence of plotly Figure
        Shown in order, each in its own panel.
    description : str
        A sentence or two for the overview card and the top of the page (plain text).
    tables : sequence of DataFrame
        Shown after the figures as plain HTML tables (values escaped, NA as ``"NA"``).
    html : sequence of str
        Trusted HTML snippets shown last, written as given (made by the caller, never
        from data it did not escape).
    """

    slug: str
    title: str
    figures: Sequence[go.Figure] = ()
    description: str = ""
    tables: Sequence[pd.DataFrame] = ()
    html: Sequence[str] = ()


def _check_pages(pages: Sequence[Page]) -> None:
    if not pages:
        raise ValueError("build_site: no pages to write")
    seen: set[str] = set()
    for k, page in enumerate(pages):
        if not isinstance(page, Page):
            raise TypeError(f"build_site: pages[{k}] is a {type(page).__name__}, not a Page")
        if not _SLUG.match(page.slug) or page.slug == "index":
            raise ValueError(
                f"build_site: pages[{k}].slug {page.slug!r} must be 1-64 of a-z 0-9 - _ "
                "(starting with a letter or digit) and not 'index'"
            )
        if page.slug in seen:
            raise ValueError(f"build_site: two pages have the slug {page.slug!r}")
        seen.add(page.slug)
        for j, fig in enumerate(page.figures):
            if not isinstance(fig, go.Figure):
                raise TypeError(
                    f"build_site: pages[{k}].figures[{j}] is a {type(fig).__name__}, not a Figure"
                )


def _timestamp(value: str | datetime) -> str:
    if isinstance(value, datetime):
        if value.tzinfo is None:
            raise ValueError("build_site: generated_at must be timezone-aware (UTC)")
        return value.astimezone(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    return str(value)


def _meta_line(
    generated_at: str, date_range: tuple[str, str] | None, inspection_version: str
) -> str:
    if date_range is None:
        dates = "no dated data"
    elif date_range[0] == date_range[1]:
        dates = f"data of {date_range[0]}"
    else:
        dates = f"data {date_range[0]} to {date_range[1]}"
    parts = [f"generated {generated_at}", dates, f"inspection {inspection_version}"]
    return " &middot; ".join(html.escape(p) for p in parts)


def _document(title: str, site_title: str, nav: str, meta: str, body: str) -> str:
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<meta name="generator" content="{GENERATOR}">
<title>{html.escape(title)} - {html.escape(site_title)}</title>
<link rel="stylesheet" href="style.css">
<script src="plotly.min.js" charset="utf-8"></script>
</head>
<body>
<header><div class="site">{html.escape(site_title)}</div><h1>{html.escape(title)}</h1></header>
{nav}
<div class="meta">{meta}</div>
<main>
{body}
</main>
<footer>Written by {GENERATOR} with plotly {html.escape(plotly.__version__)}; works offline.</footer>
</body>
</html>
"""


def _nav(pages: Sequence[Page], current: str) -> str:
    links = [("index", "Overview")] + [(p.slug, p.title) for p in pages]
    items = []
    for slug, title in links:
        cls = ' class="current"' if slug == current else ""
        items.append(f'<a href="{slug}.html"{cls}>{html.escape(title)}</a>')
    return "<nav>" + "".join(items) + "</nav>"


def render_page(page: Page, pages: Sequence[Page], *, site_title: str, meta: str) -> str:
    """The HTML of one page (pure: figures to ``<div>``s, no plotly.js inlined).

    ``meta`` is the already-escaped line of generation time, date range and version.
    """
    blocks = []
    if page.description:
        blocks.append(f'<p class="description">{html.escape(page.description)}</p>')
    for k, fig in enumerate(page.figures, start=1):
        height = fig.layout.height or 500
        div = pio.to_html(
            fig,
            full_html=False,
            include_plotlyjs=False,
            include_mathjax=False,
            div_id=f"{page.slug}-figure-{k}",
            config=PLOTLY_CONFIG,
            default_width="100%",
            default_height=f"{height}px",
            validate=True,
        )
        blocks.append(f'<div class="figure">{div}</div>')
    for table in page.tables:
        blocks.append(
            table.to_html(index=False, na_rep="NA", classes="data-table", border=0, escape=True)
        )
    blocks.extend(page.html)
    if not page.figures and not page.tables and not page.html:
        blocks.append("<p>Nothing to show for this selection.</p>")
    return _document(page.title, site_title, _nav(pages, page.slug), meta, "\n".join(blocks))


def render_index(pages: Sequence[Page], *, site_title: str, meta: str) -> str:
    """The HTML of the overview page: one card per page, linking it."""
    cards = []
    for p in pages:
        n = len(p.figures)
        count = f"{n} chart{'s' if n != 1 else ''}" + (
            f", {len(p.tables)} table(s)" if p.tables else ""
        )
        cards.append(
            f'<div class="card"><h2><a href="{p.slug}.html">{html.escape(p.title)}</a></h2>'
            f"<p>{html.escape(p.description)}</p><p>{count}</p></div>"
        )
    body = '<div class="cards">' + "".join(cards) + "</div>"
    return _document("Overview", site_title, _nav(pages, "index"), meta, body)


def _write_text(path: Path, text: str) -> None:
    """Write atomically: a temporary file in the same folder, then rename."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; the site is meant to be read by others
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def build_site(
    out_dir: str | Path,
    pages: Sequence[Page],
    *,
    generated_at: str | datetime,
    inspection_version: str,
    date_range: tuple[str, str] | None = None,
    title: str = "linesight dashboards",
) -> list[Path]:
    """Write ``index.html``, one HTML file per page, ``plotly.min.js`` and ``style.css``.

    Parameters
    ----------
    out_dir : path
        Folder to write; created when missing. It must be empty or a site written before
        by this function (it holds ``site.json``): then its pages are replaced and pages
        no longer in ``pages`` removed. Any other non-empty folder is refused, so that a
        wrong path does not mix the site with other files.
    pages : sequence of Page
        The pages, in the order of the overview and the navigation bar.
    generated_at : str or timezone-aware datetime
        When the data was read, shown on every page (the caller owns the clock).
    inspection_version : str
        Version of the inspection that made the data (package and model version).
    date_range : (str, str), optional
        First and last day of the data (``YYYY-MM-DD``), shown on every page.
    title : str
        Site title, shown above every page title.

    Returns
    -------
    list of Path
        The HTML files written, ``index.html`` first.

    Raises
    ------
    ValueError
        For an empty page list, an invalid or repeated slug, a naive ``generated_at``, or
        an ``out_dir`` that is a non-empty folder not written by this function.
    """
    _check_pages(pages)
    out = Path(out_dir)
    stamp = _timestamp(generated_at)
    if out.exists() and not out.is_dir():
        raise ValueError(f"build_site: {out} exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    marker = out / SITE_MARKER
    if any(out.iterdir()) and not marker.is_file():
        raise ValueError(
            f"build_site: {out} is not empty and holds no {SITE_MARKER}; "
            "write the site to an empty folder (or one this function wrote before)"
        )
    meta = _meta_line(stamp, date_range, inspection_version)
    _write_text(out / "plotly.min.js", plotly.offline.get_plotlyjs())
    _write_text(out / "style.css", _CSS)
    written = [out / "index.html"]
    _write_text(written[0], render_index(pages, site_title=title, meta=meta))
    for page in pages:
        path = out / f"{page.slug}.html"
        _write_text(path, render_page(page, pages, site_title=title, meta=meta))
        written.append(path)
    keep = {p.name for p in written}
    for stale in out.glob("*.html"):
        if stale.name not in keep:
            stale.unlink()
    manifest = {
        "generator": GENERATOR,
        "plotly": plotly.__version__,
        "generated_at": stamp,
        "inspection_version": inspection_version,
        "date_range": list(date_range) if date_range else None,
        "title": title,
        "pages": [{"slug": p.slug, "title": p.title, "figures": len(p.figures)} for p in pages],
    }
    _write_text(marker, json.dumps(manifest, indent=2) + "\n")
    return written
