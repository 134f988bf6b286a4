"""HTML handouts: the widget JavaScript is vendored beside the page, and the player plays with the network blocked."""
import hashlib
import re
import shutil

import pytest

from humous_lite.workshop.html_export import CACHE, NPM_PACKAGES, export_html

NEEDS_NPM = shutil.which("npm") is None and not all((CACHE / f"{n.lstrip('@').replace('/', '-')}-{v}.tgz").is_file()
                                                  for n, v in NPM_PACKAGES.items())


@pytest.fixture(scope="module")
def pages(executed_notebooks, tmp_path_factory):
    if NEEDS_NPM:
        pytest.skip("npm is not installed and the widget JavaScript is not cached: `humous export-html` cannot vendor it")
    out = tmp_path_factory.mktemp("html") / "site"
    return export_html([executed_notebooks["00_motion_representation"]], out)


@pytest.mark.slow
def test_pages_load_widgets_locally(pages):
    html = pages[0].read_text()
    remote = set(re.findall(r'(?:src|href)="(https?://[^"]+)"', html)) | set(re.findall(r"'(https?://[^']+\.m?js)'", html))
    assert all("mathjax" in u or "mermaid" in u for u in remote), remote      # only the typesetting libraries stay remote
    assert 'src="widgets/require.js"' in html and "widgets/embed-amd.js" in html and '"jupyter-threejs": "widgets/' in html
    widgets = pages[0].parent / "widgets"
    for f in ("require.js", "embed-amd.js", "jupyter-threejs/index.js", "jupyter-threejs/three.js", "jupyter-datawidgets/index.js"):
        assert (widgets / f).is_file(), f


@pytest.mark.slow
def test_export_refuses_a_folder_it_did_not_write(tmp_path, executed_notebooks):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="was not written by `humous export-html`"):
        export_html([executed_notebooks["00_motion_representation"]], tmp_path)
    with pytest.raises(FileNotFoundError, match="expected executed notebooks"):
        export_html([tmp_path / "absent.ipynb"], tmp_path / "new")


@pytest.mark.slow
@pytest.mark.browser
def test_the_player_plays_offline_in_chromium(pages):
    from test_browser import CHROMIUM, FLAGS
    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} not found: install Debian's chromium (make browser-deps)")
    from playwright.sync_api import sync_playwright
    requested = []

    def offline(route):
        if route.request.url.startswith("file:"):
            route.continue_()
        else:
            requested.append(route.request.url)
            route.abort()
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=FLAGS, headless=True)
        page = browser.new_page(viewport={"width": 1400, "height": 1000})
        page.route("**/*", offline)
        page.goto(pages[0].as_uri(), timeout=60_000)
        canvas = page.locator("canvas").first
        canvas.wait_for(state="visible", timeout=90_000)
        page.wait_for_timeout(1500)
        canvas.scroll_into_view_if_needed()
        before = canvas.screenshot()
        page.locator(".widget-play button").first.click()
        page.wait_for_timeout(1500)
        a = canvas.screenshot()
        page.wait_for_timeout(1000)
        b = canvas.screenshot()
        browser.close()
    digest = lambda x: hashlib.sha256(x).hexdigest()
    assert digest(a) != digest(b) and digest(before) != digest(a), "the canvas did not change while playing"
    assert all("mathjax" in u or "mermaid" in u for u in requested), requested   # nothing else tried the network
