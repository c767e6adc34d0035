"""The HTML report in a real browser: headless Chromium (Debian's ``chromium``, never a browser
download) loads it with no failed request and no console error, every figure decodes, and the
screenshot is a page, not a blank.  Skips with a message where Chromium or Playwright is missing."""
from __future__ import annotations

import io
import shutil
from pathlib import Path

import pytest

CHROMIUM = Path("/usr/bin/chromium")
FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
         "--disable-sync", "--no-first-run"]


@pytest.fixture(scope="module")
def browser_page(tmp_path_factory):
    if not CHROMIUM.exists() and not shutil.which("chromium"):
        pytest.skip("chromium not installed (apt-get install chromium; .ci/run does it where it can)")
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright (test extra) drives Chromium")
    profile = tmp_path_factory.mktemp("chromium-profile")
    with sync_api.sync_playwright() as p:
        try:
            ctx = p.chromium.launch_persistent_context(
                str(profile), executable_path=str(CHROMIUM if CHROMIUM.exists() else shutil.which("chromium")),
                headless=True, args=FLAGS, viewport={"width": 1100, "height": 900})
        except Exception as exc:  # noqa: BLE001 - a browser that cannot start here is a skip, not a failure
            pytest.skip(f"chromium could not be started: {exc}")
        try:
            yield ctx.new_page()
        finally:
            ctx.close()


def _open(page, path: Path) -> dict:
    seen = {"console": [], "failed": [], "requests": []}
    page.on("console", lambda m: seen["console"].append((m.type, m.text)))
    page.on("pageerror", lambda e: seen["console"].append(("pageerror", str(e))))
    page.on("requestfailed", lambda r: seen["failed"].append(r.url))
    page.on("request", lambda r: seen["requests"].append(r.url))
    page.goto(path.resolve().as_uri(), wait_until="load")
    return seen


def _check(page, path: Path, tmp_path: Path) -> None:
    seen = _open(page, path)
    errors = [m for m in seen["console"] if m[0] in ("error", "pageerror")]
    assert not errors, errors
    assert not seen["failed"], seen["failed"]
    # the page itself is the only request; figures are data: URIs (never fetched from anywhere)
    assert all(u.startswith(("file://", "data:")) for u in seen["requests"]), seen["requests"]
    broken = page.evaluate("Array.from(document.images).filter(i => !i.complete || i.naturalWidth === 0).length")
    n_img = page.evaluate("document.images.length")
    assert n_img > 0 and broken == 0
    shot = tmp_path / f"{path.parent.name}.png"
    page.screenshot(path=str(shot), full_page=True)
    from PIL import Image
    im = Image.open(io.BytesIO(shot.read_bytes())).convert("L")
    w, h = im.size
    assert w >= 1000 and h > 3000                       # a long document, laid out at the window width
    hist = im.histogram()
    dark = sum(hist[:128]) / (w * h)
    assert 0.01 < dark < 0.5                            # text and figures, neither blank nor black


def test_characterisation_report_loads_cleanly(browser_page, tmp_path):
    from cyclerkit.cell import synthetic as syn
    from cyclerkit.characterisation import characterise
    from cyclerkit.reports import render_report
    from cyclerkit.schema import RecordMetadata
    cell = syn.reference_cell("nmc")
    items = [(syn.hppc_test(cell, T, soc_step=0.25, rest_s=1200.0),
              RecordMetadata(source_path=f"cell_{T:g}C<img src=x onerror=alert(1)>.csv", format="dataframe",
                             cell_id="<script>alert(2)</script>")) for T in (10.0, 25.0)]
    r = characterise(items, thermal=False)
    out = tmp_path / "char"
    r.write(out)
    render_report(out, formats=["html"])
    _check(browser_page, out / "report.html", tmp_path)
    assert browser_page.evaluate("document.querySelectorAll('script').length") == 0
    assert "<script>alert(2)</script>" in browser_page.inner_text("body")


def test_vehicle_report_loads_cleanly(browser_page, tmp_path):
    from cyclerkit.cli import main
    out = tmp_path / "sim"
    assert main(["simulate", "--cycle", "udds", "-o", str(out), "--no-plots"]) == 0
    assert main(["procedure", "--profile", str(out / "profile.parquet"), "-o", str(out), "--no-plots"]) == 0
    assert main(["report", str(out), "--format", "html"]) == 0
    _check(browser_page, out / "report.html", tmp_path)
