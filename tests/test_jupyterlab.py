"""Notebook 02's widgets in a real JupyterLab, driven by the mouse in headless Chromium.

A JupyterLab server on a free loopback port (random token, settings, runtime and data directories
in a temporary directory) serves a copy of ``notebooks/02_outer_loop_design.ipynb``; Chromium
(Playwright, the system binary) opens it, runs all cells, drags the kp slider from the certified
kp = 4 to its left end (kp = 0.01 < 1: Criterion 2 fails at w = 0), and the verdict text and the
Criterion 2 figure must change in the page. The server is stopped through its own process, and
the kernel it started must be gone too. Every wait is on a page condition, with a timeout that
says what did not happen.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import pytest

from flatdesign.report.browser_check import CHROMIUM, CHROMIUM_FLAGS, unavailable_reason

NOTEBOOK = Path(__file__).resolve().parent.parent / "notebooks" / "02_outer_loop_design.ipynb"
REASON = unavailable_reason()
pytestmark = pytest.mark.skipif(REASON is not None, reason=f"JupyterLab browser test: {REASON}")

SERVER_START_TIMEOUT_S = 90
SERVER_STOP_TIMEOUT_S = 30
APP_TIMEOUT_MS = 90_000       # JupyterLab's front end loaded and the notebook's kernel ready
RUN_ALL_TIMEOUT_MS = 120_000  # all cells run, the widget and its three figures shown
UPDATE_TIMEOUT_MS = 60_000    # the callback re-certified and redrew after the slider moved

# The widget box of the explorer: verdict text and its figures (Image widgets).
_STATE = """() => {
  const box = document.querySelector('.jp-OutputArea .widget-vbox');
  if (!box) return null;
  const verdict = box.querySelector('.widget-html-content');
  const kp = Array.from(box.querySelectorAll('.widget-hslider'))
    .find(s => s.querySelector('.widget-label').textContent.startsWith('kp'));
  const images = Array.from(box.querySelectorAll('img.widget-image'))
    .filter(i => i.complete && i.naturalWidth > 0).map(i => i.src);
  return {verdict: verdict ? verdict.innerText : '', kp: kp ? kp.querySelector('.widget-readout').innerText : '',
          images};
}"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _children(pid: int) -> list[int]:
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie waiting for its (new) parent is gone for our purposes
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


@pytest.fixture
def lab(tmp_path):
    """A JupyterLab server on a copy of notebook 02; yields ``(base_url, token)``; stopped afterwards."""
    root = tmp_path / "root"
    root.mkdir()
    shutil.copy(NOTEBOOK, root / NOTEBOOK.name)
    settings = tmp_path / "settings"
    # no "get notified about Jupyter news?" pop-up over the page
    (settings / "@jupyterlab" / "apputils-extension").mkdir(parents=True)
    (settings / "@jupyterlab" / "apputils-extension" / "notification.jupyterlab-settings").write_text(
        json.dumps({"fetchNews": "false"}))
    env = dict(os.environ, JUPYTER_CONFIG_DIR=str(tmp_path / "config"), JUPYTER_DATA_DIR=str(tmp_path / "data"),
               JUPYTER_RUNTIME_DIR=str(tmp_path / "runtime"), JUPYTERLAB_SETTINGS_DIR=str(settings),
               JUPYTERLAB_WORKSPACES_DIR=str(tmp_path / "workspaces"), IPYTHONDIR=str(tmp_path / "ipython"))
    env.pop("FLATDESIGN_HEADLESS", None)  # a person's JupyterLab: nothing tells the notebook it is tested
    port, token = _free_port(), secrets.token_hex(24)
    cmd = [sys.executable, "-m", "jupyterlab", "--no-browser", "--ServerApp.ip=127.0.0.1",
           f"--ServerApp.port={port}", "--ServerApp.port_retries=0", f"--IdentityProvider.token={token}",
           f"--ServerApp.root_dir={root}", "--LabApp.expose_app_in_browser=True", "--LabApp.news_url=",
           "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate"]
    if os.geteuid() == 0:  # CI runs as root
        cmd.append("--allow-root")
    log_path = tmp_path / "jupyterlab.log"
    with open(log_path, "w") as log:
        proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    base = f"http://127.0.0.1:{port}"
    children = []
    try:
        deadline = time.monotonic() + SERVER_START_TIMEOUT_S
        while True:
            if proc.poll() is not None:
                pytest.fail(f"JupyterLab exited with {proc.returncode} at start:\n{log_path.read_text()[-3000:]}")
            try:
                with urllib.request.urlopen(f"{base}/api/status?token={token}", timeout=2):
                    break
            except OSError:
                if time.monotonic() > deadline:
                    pytest.fail(f"JupyterLab did not answer on {base} within {SERVER_START_TIMEOUT_S} s:\n"
                                f"{log_path.read_text()[-3000:]}")
                time.sleep(0.2)
        yield base, token
        children = _children(proc.pid)
    finally:
        children = children or _children(proc.pid)
        proc.terminate()  # SIGTERM: the server shuts its kernels down, then exits
        try:
            proc.wait(SERVER_STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            pytest.fail(f"JupyterLab did not stop within {SERVER_STOP_TIMEOUT_S} s of SIGTERM")
    deadline = time.monotonic() + SERVER_STOP_TIMEOUT_S
    while any(_alive(c) for c in children) and time.monotonic() < deadline:
        time.sleep(0.1)
    stray = [c for c in children if _alive(c)]
    for c in stray:
        os.kill(c, 9)
    assert not stray, f"processes of the JupyterLab server still running after it stopped: {stray}"


def _wait(page, condition: str, arg, timeout_ms: int, what: str):
    """Wait for the JS predicate ``condition(state, arg)`` on the widget's state; fail saying ``what``."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    try:
        page.wait_for_function(f"([arg]) => {{ const s = ({_STATE})(); return !!s && ({condition})(s, arg); }}",
                               arg=[arg], timeout=timeout_ms, polling=100)
    except PlaywrightTimeout:
        pytest.fail(f"{what} within {timeout_ms / 1000:.0f} s; the widget shows: "
                    f"{page.evaluate(_STATE)!r}"[:2000])
    return page.evaluate(_STATE)


def test_kp_slider_moves_verdict_and_figure_in_jupyterlab(lab):
    from playwright.sync_api import sync_playwright

    base, token = lab
    left = []
    with tempfile.TemporaryDirectory(prefix="flatdesign-chromium-") as profile, sync_playwright() as pw:
        context = pw.chromium.launch_persistent_context(
            profile, executable_path=str(CHROMIUM), headless=True, args=list(CHROMIUM_FLAGS),
            viewport={"width": 1280, "height": 1000})
        try:
            def route(r):  # only the local server; anything else is recorded and aborted
                if r.request.url.startswith((base + "/", "data:", "blob:")):
                    r.continue_()
                else:
                    left.append(r.request.url)
                    r.abort("blockedbyclient")
            context.route("**/*", route)
            page = context.new_page()
            page.goto(f"{base}/lab/tree/{NOTEBOOK.name}?token={token}", timeout=APP_TIMEOUT_MS)
            page.wait_for_function("() => window.jupyterapp !== undefined", timeout=APP_TIMEOUT_MS)
            kernel = page.evaluate("""async (name) => {
                const app = window.jupyterapp;
                await app.restored;
                let panel = app.shell.currentWidget;
                while (!(panel && panel.sessionContext && panel.context.path === name)) {
                  await new Promise(r => setTimeout(r, 100));
                  panel = app.shell.currentWidget;
                }
                await panel.context.ready;
                await panel.sessionContext.ready;
                return panel.sessionContext.session && panel.sessionContext.session.kernel.name;
            }""", NOTEBOOK.name)
            assert kernel == "python3", f"notebook opened with kernel {kernel!r}"
            page.evaluate("() => window.jupyterapp.commands.execute('notebook:run-all-cells')")

            before = _wait(page, "(s) => s.images.length === 3 && s.verdict.includes('Criterion 2 ✔ holds')", None,
                           RUN_ALL_TIMEOUT_MS, "the explorer did not show a holding Criterion 2 and three figures")
            assert float(before["kp"]) > 1

            # drag the kp handle to the left end of its track, as a person would
            slider = page.locator(".jp-OutputArea .widget-hslider", has=page.locator(".widget-label",
                                                                                     has_text="kp"))
            handle, track = slider.locator(".noUi-handle"), slider.locator(".noUi-target")
            h, t = handle.bounding_box(), track.bounding_box()
            page.mouse.move(h["x"] + h["width"] / 2, h["y"] + h["height"] / 2)
            page.mouse.down()
            page.mouse.move(t["x"] - 20, h["y"] + h["height"] / 2, steps=8)
            page.mouse.up()

            after = _wait(page, "(s, first) => s.verdict.includes('Criterion 2 ✘ fails') && parseFloat(s.kp) < 1 "
                          "&& s.images.length >= 2 && s.images[0] !== first", before["images"][0],
                          UPDATE_TIMEOUT_MS, "after the slider moved, the verdict or the Criterion 2 figure did "
                          "not change")
            assert "Criterion 1 ✔ holds" in after["verdict"]  # still stable: only the margin is lost
            assert float(after["kp"]) == pytest.approx(0.01)  # the slider's minimum, 10^-2
        finally:
            context.close()
    assert not left, f"requests that tried to leave the machine: {left}"
