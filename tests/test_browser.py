"""JupyterLab renders the 3D player: a real headless Chromium (Debian's) driven by playwright.

Starts JupyterLab on 127.0.0.1 with a token on the executed smoke copy of notebook 00, runs all
cells in the browser, and checks that the player's <canvas> appears inside the widget output, that no
"Error displaying widget" text shows, and that the canvas changes while the animation plays.
Screenshots are kept under build/browser/.
"""
import hashlib
import os
import secrets
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from conftest import ROOT

CHROMIUM = Path("/usr/bin/chromium")
ARTIFACTS = ROOT / "build" / "browser"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--no-first-run",
         "--disable-component-update", "--disable-sync", "--disable-quic", "--use-angle=swiftshader",
         "--enable-unsafe-swiftshader"]

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def lab(executed_notebooks, tmp_path_factory):
    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} not found: install Debian's chromium (make browser-deps) to run the browser test")
    pytest.importorskip("playwright")
    root = tmp_path_factory.mktemp("lab")
    shutil.copy(executed_notebooks["00_motion_representation"], root / "player.ipynb")
    port, token = _free_port(), secrets.token_hex(16)
    env = dict(os.environ, JUPYTER_CONFIG_DIR=str(root / ".jupyter"), JUPYTER_RUNTIME_DIR=str(root / ".runtime"))
    log = open(root / "lab.log", "w")
    proc = subprocess.Popen(
        [sys.executable, "-m", "jupyterlab", "--no-browser", "--ip=127.0.0.1", f"--port={port}",
         f"--IdentityProvider.token={token}", f"--ServerApp.root_dir={root}", "--ServerApp.open_browser=False",
         "--LabApp.news_url=", "--allow-root", "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate"],
        stdout=log, stderr=subprocess.STDOUT, env=env)
    url = f"http://127.0.0.1:{port}"
    deadline = time.time() + 90
    while time.time() < deadline:
        try:
            urllib.request.urlopen(f"{url}/api/status?token={token}", timeout=2)
            break
        except Exception:
            if proc.poll() is not None:
                raise RuntimeError(f"JupyterLab exited early:\n{(root / 'lab.log').read_text()[-2000:]}")
            time.sleep(0.5)
    else:
        proc.terminate()
        raise RuntimeError("JupyterLab did not start within 90 s")
    yield url, token
    proc.terminate()
    try:
        proc.wait(20)
    except subprocess.TimeoutExpired:
        proc.kill()
    log.close()


def _wait_for_idle_kernel(url, token, timeout=120):
    import json
    deadline = time.time() + timeout
    while time.time() < deadline:
        sessions = json.load(urllib.request.urlopen(f"{url}/api/sessions?token={token}", timeout=5))
        if sessions and sessions[0]["kernel"]["execution_state"] == "idle":
            return
        time.sleep(0.5)
    raise RuntimeError(f"no idle kernel after {timeout} s (sessions: {sessions})")


def test_player_renders_and_plays(lab):
    from playwright.sync_api import sync_playwright

    url, token = lab
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=FLAGS, headless=True)
        page = browser.new_page(viewport={"width": 1400, "height": 1000})
        console = []
        page.on("console", lambda m: console.append(f"{m.type}: {m.text}"))
        page.goto(f"{url}/lab/tree/player.ipynb?token={token}", timeout=90_000)
        page.wait_for_selector(".jp-Notebook", timeout=90_000)
        # a server may ask which kernel to start (as it would ask a person): take the proposed one
        try:
            page.locator(".jp-Dialog button", has_text="Select").first.click(timeout=8_000)
        except Exception:
            pass
        _wait_for_idle_kernel(url, token)
        # Run > Run All Cells, through the menu a person would use
        page.locator(".lm-MenuBar-item").filter(has_text="Run").first.click()
        try:
            page.locator(".lm-Menu-item").filter(has_text="Run All Cells").first.click(timeout=10_000)
        except Exception:
            page.screenshot(path=str(ARTIFACTS / "menu.png"))
            raise
        canvas = page.locator(".jp-OutputArea-output canvas").first
        try:
            canvas.wait_for(state="visible", timeout=180_000)
        except Exception:
            page.screenshot(path=str(ARTIFACTS / "no_canvas.png"), full_page=True)
            (ARTIFACTS / "console.log").write_text("\n".join(console))
            raise
        page.wait_for_timeout(2000)
        canvas.scroll_into_view_if_needed()
        text = page.locator(".jp-Notebook").inner_text()
        assert "Error displaying widget" not in text
        output = page.locator(".jp-OutputArea-output", has=page.locator("canvas")).first
        play = output.locator(".widget-play button:has(i.fa-play)")
        shot_a = canvas.screenshot(path=str(ARTIFACTS / "player_before_play.png"))
        play.click()
        page.wait_for_timeout(1500)
        shot_b = canvas.screenshot(path=str(ARTIFACTS / "player_playing_1.png"))
        page.wait_for_timeout(1000)
        shot_c = canvas.screenshot(path=str(ARTIFACTS / "player_playing_2.png"))
        page.screenshot(path=str(ARTIFACTS / "page.png"))
        (ARTIFACTS / "console.log").write_text("\n".join(console))
        browser.close()
    digest = lambda b: hashlib.sha256(b).hexdigest()
    assert digest(shot_b) != digest(shot_c), "the canvas did not change while playing"
    assert digest(shot_a) != digest(shot_b)
