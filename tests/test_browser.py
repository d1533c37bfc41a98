"""A real browser opens the exported HTML: the arm is drawn and no JavaScript error is raised.

Needs Debian's chromium (`.ci/run` installs it). Without it the test is skipped locally,
and fails under CI=true, where its absence is a broken set-up.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess

import numpy as np
import pytest

import pdtilc_pin as p
from pdtilc_pin.app.visualize import export_html

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--window-size=1000,700",
    "--virtual-time-budget=2000",
]
ERROR_HOOK = """<script>
window.__pdtilc_errors = [];
window.addEventListener("error", e => window.__pdtilc_errors.push(String(e.message)));
window.addEventListener("unhandledrejection", e => window.__pdtilc_errors.push(String(e.reason)));
window.addEventListener("load", () => setTimeout(() => {
  const el = document.createElement("pre"); el.id = "pdtilc-errors";
  el.textContent = "ERRORS:" + JSON.stringify(window.__pdtilc_errors); document.body.appendChild(el);
}, 500));
</script>"""

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    if CHROMIUM is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is not installed, but CI must run the browser test (.ci/run installs it)")
        pytest.skip("chromium is not installed (apt-get install chromium)")
    out = tmp_path_factory.mktemp("browser")
    robot = p.load_robot("two_link")
    result = p.run_ilc(
        robot,
        p.SinusoidReference.paper(),
        p.PredefinedTimeSurface.paper(Ts=0.5),
        p.PDTypeILC.paper(),
        trials=2,
        duration=1.0,
        seed=0,
    )
    html = export_html(result, out / "trials.html", speed=0.5)
    # Same page with an error hook first, so the DOM dump reports every JavaScript error.
    hooked = out / "hooked.html"
    hooked.write_text(html.read_text().replace("<head>", "<head>" + ERROR_HOOK, 1))
    return out, html, hooked


def _chromium(out, *args, timeout=120):
    profile = out / f"profile{len(list(out.glob('profile*')))}"
    return subprocess.run(
        [CHROMIUM, *FLAGS, f"--user-data-dir={profile}", *args], capture_output=True, text=True, timeout=timeout
    )


def test_page_raises_no_javascript_error(page):
    out, _, hooked = page
    dom = _chromium(out, "--dump-dom", hooked.as_uri()).stdout
    match = re.search(r'<pre id="pdtilc-errors">ERRORS:(.*?)</pre>', dom, flags=re.S)
    assert match, "the page never finished loading: " + dom[-2000:]
    assert match.group(1) == "[]", match.group(1)
    assert "meshcat-pane" in dom


def test_screenshot_shows_the_arm(page):
    from PIL import Image

    out, html, _ = page
    shot = out / "shot.png"
    _chromium(out, f"--screenshot={shot}", html.as_uri())
    assert shot.is_file()
    rgb = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    # Link 1 is blue (0.2, 0.4, 0.8) and link 2 orange (0.9, 0.5, 0.1); the background is a grey gradient.
    blue = (b > 150) & (r < 110) & (g > 60) & (g < 160) & (b - r > 80)
    orange = (r > 150) & (g > 60) & (g < 180) & (b < 90) & (r - b > 100)
    assert blue.sum() > 300, f"only {blue.sum()} blue arm pixels"
    assert orange.sum() > 150, f"only {orange.sum()} orange arm pixels"
    # And they are where the arm is: near the middle of the view, not scattered over it.
    ys, xs = np.nonzero(blue | orange)
    assert 0.2 * rgb.shape[1] < xs.mean() < 0.8 * rgb.shape[1] and 0.15 * rgb.shape[0] < ys.mean() < 0.85 * rgb.shape[0]


def test_error_hook_does_catch_errors(page):
    """The no-error check above can fail: a page that throws is reported."""
    out, _, hooked = page
    broken = out / "broken.html"
    broken.write_text(hooked.read_text().replace("</body>", '<script>throw new Error("boom")</script></body>', 1))
    dom = _chromium(out, "--dump-dom", broken.as_uri()).stdout
    match = re.search(r'<pre id="pdtilc-errors">ERRORS:(.*?)</pre>', dom, flags=re.S)
    assert match and "boom" in match.group(1)
