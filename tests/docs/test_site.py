"""The built docs site opened in headless Chromium (Debian's ``chromium``, installed by scripts/install-test-deps):
the index, a guide and the config reference each render with their navigation (screenshots in
``runs/docs-screenshots/``), and the search page finds pages. scripts/test builds the site first (scripts/docs)."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
SITE = ROOT / "docs" / "_build" / "html"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")

pytestmark = [
    pytest.mark.skipif(CHROMIUM is None, reason="no chromium on PATH (scripts/install-test-deps installs it)"),
    pytest.mark.skipif(not (SITE / "index.html").exists(), reason="no built docs site (scripts/docs builds it)"),
]

PAGES = {  # page -> (its title, what the page's body must show: a regular expression)
    "index": ("flexrt", r"Every exit path, Ctrl-C and SIGTERM included, leaves the drive"),
    "guides/first-bench": ("The first bench", r'scripts/hil<span class="w"> </span>--duration'),
    "reference/config": ("Configuration keys", r'<td><p><code[^>]*><span class="pre">rate_hz</span></code></p></td>'),
}


def chromium(profile: Path, *args: str) -> subprocess.CompletedProcess[str]:
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--no-first-run",
           f"--user-data-dir={profile}", "--virtual-time-budget=5000", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)


@pytest.mark.parametrize("page", list(PAGES))
def test_page_renders_with_its_navigation(page: str, tmp_path: Path) -> None:
    url = (SITE / f"{page}.html").as_uri()
    out = ROOT / "runs" / "docs-screenshots"
    out.mkdir(parents=True, exist_ok=True)
    png = out / f"{page.replace('/', '-')}.png"
    png.unlink(missing_ok=True)
    shot = chromium(tmp_path, "--window-size=1280,900", f"--screenshot={png}", url)
    assert png.exists(), f"no screenshot of {page}: {shot.stderr[-500:]}"
    import matplotlib.image

    pixels = matplotlib.image.imread(png)
    assert pixels.shape[:2] == (900, 1280)
    assert float(np.std(pixels[..., :3])) > 0.05, f"{png}: the page rendered blank"

    dom = chromium(tmp_path, "--dump-dom", url).stdout
    title, text = PAGES[page]
    assert re.search(rf"<h1>{re.escape(title)}<a class=\"headerlink\"", dom), f"{page}: no heading {title!r}"
    assert re.search(text, dom), f"{page}: {text!r} not rendered"
    nav = re.search(r'<div class="sidebar-tree">(.*?)</div>', dom, re.S)
    assert nav, f"{page}: no navigation sidebar"
    captions = re.findall(r'<span class="caption-text">([^<]+)</span>', nav.group(1))
    assert captions[:4] == ["Guides", "Reference", "Explanation", "Results"], f"{page}: navigation {captions}"
    links = re.findall(r'<a class="reference internal" href="([^"]*)"', nav.group(1))
    assert len(links) >= 20, f"{page}: {len(links)} links in the navigation"


def test_search_page_finds_pages(tmp_path: Path) -> None:
    dom = chromium(tmp_path, "--dump-dom", (SITE / "search.html").as_uri() + "?q=watchdog").stdout
    m = re.search(r"Search finished, found (\d+) pages? matching the search query", dom)
    assert m, "the search page did not finish a search"
    assert int(m.group(1)) > 0
    assert 'href="guides/' in dom or 'href="explanation/' in dom
