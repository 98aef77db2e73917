"""``index.html``: self-contained (every referenced file exists, nothing from the network) and opens in a browser.

The browser test drives Debian's ``chromium`` with Playwright (its Python package only; no
downloaded browser) and skips where either is missing. Its screenshot goes to the test's
temporary folder; ``TRACS_UPDATE_SCREENSHOT=1`` also refreshes ``docs/report_screenshot.png``
(tests never change the checkout unless asked to).
"""

from __future__ import annotations

import os
import shutil
from html.parser import HTMLParser
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parents[2] / "docs"
CHROMIUM = shutil.which("chromium") or ("/usr/bin/chromium" if Path("/usr/bin/chromium").is_file() else None)
LAUNCH_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
               "--disable-component-update", "--disable-sync", "--no-first-run"]


class _Refs(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.refs: list[tuple[str, str]] = []
        self.tags: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append(tag)
        for name, value in attrs:
            if name in ("src", "href") and value is not None:
                self.refs.append((tag, value))


def _parse(index: Path) -> _Refs:
    parser = _Refs()
    parser.feed(index.read_text(encoding="utf-8"))
    return parser


def test_every_referenced_file_exists_and_nothing_is_remote(report_runs) -> None:
    index = report_runs.report.index
    parsed = _parse(index)
    images = [v for t, v in parsed.refs if t == "img"]
    assert len(images) == len(report_runs.report.figures)
    for _, ref in parsed.refs:
        assert "://" not in ref and not ref.startswith("//"), ref
        assert (index.parent / ref).is_file(), ref
    assert "script" not in parsed.tags and "link" not in parsed.tags  # no external CSS/JS
    assert parsed.tags.count("table") == 2  # Table 1 and the gate rates


def test_index_opens_in_a_headless_browser(report_runs, tmp_path) -> None:
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright (pip install playwright) not installed")
    if CHROMIUM is None:
        pytest.skip("no chromium installed (apt-get install -y chromium)")
    index = report_runs.report.index
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=LAUNCH_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 1500}, device_scale_factor=0.5)
            page.goto(index.as_uri())
            page.wait_for_load_state("load")
            images = page.evaluate(
                "() => Array.from(document.images).map(i => [i.getAttribute('src'), i.complete, i.naturalWidth])")
            assert len(images) == len(report_runs.report.figures)
            assert all(done and width > 0 for _, done, width in images), images
            tables = page.evaluate(
                "() => Array.from(document.querySelectorAll('table')).map(t => [t.rows.length, "
                "t.getBoundingClientRect().height])")
            assert len(tables) == 2 and all(rows > 2 and height > 0 for rows, height in tables), tables
            assert page.locator("table.table1 td", has_text="ToyB").count() >= 1
            shot = tmp_path / "report_screenshot.png"
            page.screenshot(path=str(shot))
        finally:
            browser.close()
    assert shot.stat().st_size > 1000
    if os.environ.get("TRACS_UPDATE_SCREENSHOT") == "1":
        shutil.copyfile(shot, DOCS / "report_screenshot.png")
