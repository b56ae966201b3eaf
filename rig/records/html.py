"""Pieces of the self-contained HTML reports (a run's report.html, a sweep's): escaped text,
tables, figures embedded as ``data:`` URIs and linked to their file beside the page, the page."""

from __future__ import annotations

import base64
import html
from pathlib import Path
from typing import Any
from urllib.parse import quote

REPORT = "report.html"
"""A run's (or a sweep's) report, in its folder."""
MIME = {".svg": "image/svg+xml", ".png": "image/png"}
"""The figure files a page embeds, by suffix."""
STYLE = ("body{font-family:sans-serif;max-width:1100px;margin:auto}"
         "table{border-collapse:collapse;margin:8px 0}"
         "td,th{border:1px solid #bbb;padding:2px 8px;text-align:right}"
         "pre{background:#f4f4f4;padding:6px;overflow-x:auto}")


def e(text: Any) -> str:
    """``text`` escaped for HTML."""
    return html.escape(str(text))


def href(name: str) -> str:
    """A link target for a file beside the page."""
    return e(quote(name))


def fmt(v: Any) -> str:
    """A table cell: — for None, 4 significant digits for floats."""
    if v is None:
        return "—"
    if isinstance(v, float):
        return f"{v:.4g}"
    return e(v)


def table(title: str, head: list[str], rows: list[list[Any]]) -> str:
    th = "".join(f"<th>{e(h)}</th>" for h in head)
    body = "".join("<tr>" + "".join(f"<td>{fmt(c)}</td>" for c in r) + "</tr>" for r in rows)
    return f"<h2>{e(title)}</h2><table><tr>{th}</tr>{body}</table>"


def figure(path: Path) -> str:
    """A figure (SVG or PNG) embedded in the page as a ``data:`` URI, linked to its file beside
    the page."""
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    mime = MIME.get(path.suffix, "application/octet-stream")
    return (f'<h2>{e(path.stem)}</h2><a href="{href(path.name)}"><img alt="{e(path.stem)}" '
            f'src="data:{mime};base64,{data}" style="max-width:100%"></a>')


def write_page(path: Path, title: str, parts: list[str]) -> Path:
    """Write the page ``path`` with ``title`` and the HTML ``parts`` in order."""
    path.write_text(f"<!doctype html><html><head><meta charset='utf-8'><title>{e(title)}"
                    f"</title><style>{STYLE}</style></head><body>{''.join(parts)}</body></html>")
    return path
