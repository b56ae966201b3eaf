"""The report (rig.runs.report): what its adaptation figure centres on, and a report.html that
holds its figures, configuration and version when kept alone."""

from __future__ import annotations

import base64
import json
import shutil
from html.parser import HTMLParser
from xml.etree import ElementTree

import numpy as np

from rig import config, scenario
from rig.runs.pipeline import run_sil
from rig.runs.report import adaptation_windows, screen
from tests.conftest import REPO

MOVES = [{"start_s": 1.0, "target_rad": 0.5}, {"start_s": 12.0, "target_rad": 0.0}]


def test_a_trace_cut_for_the_screen_keeps_every_peak() -> None:
    """25 000 ticks of a 2 Hz ringing with one 1-tick spike come out as 2000 points that keep
    the spike, the extremes of each stretch, the time span, and nan only where all are nan."""
    t = np.arange(25_000) * 0.002
    y = 0.01 * np.sin(2 * np.pi * 2.0 * t)
    y[12_345] = 0.5
    gaps = np.where(t < 1.0, np.nan, 1.0)
    ts, ys, gs = screen(t, y, gaps)
    assert len(ts) == len(ys) == len(gs) == 2000
    assert ys.max() == 0.5 and ys.min() == y.min() and (ts[0], ts[-1]) == (t[0], t[-1])
    assert np.all(np.diff(ts) >= 0)
    assert np.isnan(gs[ts < 0.9]).all() and (gs[ts > 1.1] == 1.0).all()
    head = (t[:500], y[:500])
    assert all(a is b for a, b in zip(screen(*head), head, strict=True))  # as they are


def test_plant_and_link_events_are_the_windows_when_there_are_any() -> None:
    events = [{"at_s": 15.0, "kind": "delay", "value": 0.56},
              {"at_s": 8.0, "kind": "link_cut", "value": 0.3}]
    assert adaptation_windows(events, MOVES) == events[:1]


def test_without_them_each_move_is_a_window() -> None:
    got = adaptation_windows([{"at_s": 8.0, "kind": "link_cut", "value": 0.3}], MOVES)
    assert got == [{"at_s": 1.0, "kind": "move", "value": 0.5},
                   {"at_s": 12.0, "kind": "move", "value": 0.0}]


TINY = """
[scenario]
name = "tiny"
description = "one move, for the report"
duration_s = 3.0

[[moves]]
at_s = 0.5
to_rad = 0.3
duration_s = 0.4
"""


def test_a_report_kept_alone_still_shows_its_figures_config_and_version(tmp_path):
    """report.html copied out of its run folder: every figure is in it (a data: URI that
    decodes to an SVG), the tip figure first; the configuration (its password hidden), the
    version and links to the files beside it that exist are there."""
    (tmp_path / "tiny.toml").write_text(TINY)
    cfg = config.load(REPO / "hil.toml", ["link.security.password=s3cret"])
    _, folder = run_sil(scenario.load(str(tmp_path / "tiny.toml")), cfg, tmp_path / "runs")
    alone = tmp_path / "artifact" / "report.html"
    alone.parent.mkdir()
    shutil.copyfile(folder / "report.html", alone)
    page = Page()
    page.feed(alone.read_text())
    assert [alt for alt, _ in page.images] == ["tip", "estimates", "sentinels", "adaptation"]
    for alt, src in page.images:
        assert src.startswith("data:image/svg+xml;base64,"), alt
        svg = base64.b64decode(src.split(",", 1)[1], validate=True)
        assert svg == (folder / f"{alt}.svg").read_bytes(), "the figure stays beside it too"
        assert ElementTree.fromstring(svg).tag.endswith("svg"), alt
    for name in ("trace.csv", "metrics.json", "config.toml", "scenario.toml", "version.json"):
        assert name in page.links and (folder / name).is_file(), name
    assert all((folder / href).is_file() for href in page.links if not href.startswith("data"))
    text = alone.read_text()
    assert "[link.security]" in text and "forward_delay_s" in text, "the configuration"
    assert "s3cret" not in text and "s3cret" not in (folder / "config.toml").read_text()
    version = json.loads((folder / "version.json").read_text())
    assert version["git_commit"] and version["git_commit"] in text
    assert f"<td>{version['flexhil']}</td>" in text and version["python"] in text


class Page(HTMLParser):
    """The images (alt, src) and links (href) of an HTML page."""

    def __init__(self) -> None:
        super().__init__()
        self.images: list[tuple[str, str]] = []
        self.links: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        if tag == "img":
            self.images.append((a.get("alt") or "", a.get("src") or ""))
        elif tag == "a":
            self.links.append(a.get("href") or "")
