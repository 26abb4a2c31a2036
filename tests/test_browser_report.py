"""Issue 12, item 7: report.html checked in a real headless browser (Debian's chromium).

The page is the one ``slipwmr reproduce`` writes (``tests/reproduced_once.py``). A
temporary copy gets a script that, once the page has loaded, writes into the DOM
which ``<img>`` elements failed to decode (``naturalWidth == 0``); chromium's
``--dump-dom`` returns that DOM. A ``--screenshot`` of the page must not be blank.
The detector is tested both ways: a copy with a broken image must be caught.

Skipped only when chromium is absent and ``CI`` is unset; in CI it must run
(``.ci/run`` installs chromium).
"""

from __future__ import annotations

import html
import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from reproduced_once import reproduced

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
IN_CI = bool(os.environ.get("CI"))

if CHROMIUM is None and not IN_CI:
    pytest.skip("chromium is not installed (apt-get install chromium; CI installs it in "
                ".ci/run and then runs this test)", allow_module_level=True)

pytestmark = pytest.mark.slow

_CHECK = """<script>
window.addEventListener("load", () => {
  const imgs = [...document.images];
  const out = document.createElement("pre");
  out.id = "img-check";
  out.textContent = JSON.stringify({
    total: imgs.length,
    broken: imgs.filter(i => !i.complete || i.naturalWidth === 0).map(i => i.alt),
    sizes: imgs.map(i => [i.naturalWidth, i.naturalHeight]),
    title: document.title,
    h1: document.querySelector("h1") ? document.querySelector("h1").textContent : "",
  });
  document.body.appendChild(out);
});
</script>"""


def _chromium(page: Path, profile: Path, *args: str) -> subprocess.CompletedProcess[str]:
    assert CHROMIUM is not None, "chromium is missing in CI: .ci/run must install it"
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
           "--no-first-run", "--disable-background-networking", "--disable-component-update",
           "--disable-sync", f"--user-data-dir={profile}", *args, page.resolve().as_uri()]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=True)


def _image_check(page: Path, tmp: Path) -> dict[str, object]:
    probe = tmp / f"probe-{page.name}"
    text = page.read_text()
    assert text.count("</body>") == 1
    probe.write_text(text.replace("</body>", _CHECK + "</body>"))
    dom = _chromium(probe, tmp / f"profile-{page.stem}", "--virtual-time-budget=10000",
                    "--dump-dom").stdout
    m = re.search(r'<pre id="img-check">(.*?)</pre>', dom, flags=re.S)
    assert m is not None, f"the check script did not run; DOM starts {dom[:300]!r}"
    result: dict[str, object] = json.loads(html.unescape(m[1]))
    return result


@pytest.fixture(scope="module")
def page(tmp_path_factory: pytest.TempPathFactory) -> Path:
    assert CHROMIUM is not None, "chromium is missing in CI: .ci/run must install it"
    return reproduced(tmp_path_factory) / "report.html"


def test_every_image_of_the_report_loads(page: Path, tmp_path: Path) -> None:
    res = _image_check(page, tmp_path)
    n_img = page.read_text().count("<img ")
    assert res["title"] == "slipwmr report" and "does the paper hold up" in str(res["h1"])
    assert res["total"] == n_img >= 25, res["total"]
    assert res["broken"] == [], res["broken"]
    sizes = np.array(res["sizes"])
    assert np.all(sizes >= 100), sizes
    # the two animations decoded at their frame size
    gif = Image.open(page.parent / "turning" / "anim_turning.gif")
    assert [gif.width, gif.height] in sizes.tolist()


def test_the_image_check_catches_a_broken_image(page: Path, tmp_path: Path) -> None:
    broken = tmp_path / "broken.html"
    text = page.read_text()
    bad = "<img alt='deliberately broken' src='data:image/png;base64,AAAAAAAA'>"
    broken.write_text(text.replace("<h1>", bad + "<h1>", 1))
    res = _image_check(broken, tmp_path)
    assert res["broken"] == ["deliberately broken"]
    assert res["total"] == text.count("<img ") + 1


def test_the_screenshot_is_not_blank(page: Path, tmp_path: Path) -> None:
    shot = tmp_path / "shot.png"
    _chromium(page, tmp_path / "profile-shot", "--window-size=1200,4000",
              "--hide-scrollbars", f"--screenshot={shot}")
    img = np.asarray(Image.open(shot).convert("L"), dtype=float)
    assert img.shape == (4000, 1200)
    assert img.std() > 20, f"pixel standard deviation {img.std():.1f}: the page looks blank"
    ink = np.mean(img < 200)  # text, lines and plots, against the white page
    assert 0.02 < ink < 0.9, ink
    # not one flat band: the top (headings, table) and the bottom (figures) both have ink
    assert np.mean(img[:1000] < 200) > 0.01 and np.mean(img[3000:] < 200) > 0.01
