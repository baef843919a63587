"""Open the rendered reports in headless Chromium with the network cut off, and check what a reader sees.

:func:`check_pages` loads each page from ``file://`` in the system Chromium
(driven by Playwright, never a browser of Playwright's own), aborts every
request that is not a local file, and records per page:

* console errors, page errors and failed local loads (a missing file);
* every request that tried to leave the machine (aborted, so none did);
* whether MathJax loaded and finished typesetting, how many equations it
  rendered, TeX errors, and raw TeX (``\\begin{``, ``$\\displaystyle``, ``$...\\cmd...$``)
  still visible outside code;
* every ``<img>``: decoded, with a non-zero natural size;
* a full-page screenshot.

``python -m flatdesign.report`` runs :func:`check_reports` at its end when
:func:`unavailable_reason` is ``None``; the tests run it too.

Examples
--------
A check lists what it found wrong; with a browser at hand, ``check_pages([path])`` makes one per page:

>>> check = PageCheck(page="p.html", images=2, broken_images=("figures/none.png",))
>>> check.ok, check.problems
(False, ('image not shown: figures/none.png',))
>>> unavailable_reason("/nonexistent/chromium")
'no Chromium at /nonexistent/chromium'
"""

from __future__ import annotations

import json
import os
import re
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

from flatdesign.errors import OutputPathError

__all__ = ["CHROMIUM", "CHROMIUM_FLAGS", "PageCheck", "unavailable_reason", "check_pages", "check_reports",
           "write_results"]

CHROMIUM = Path("/usr/bin/chromium")
# No first-run, sync, component or background traffic: the only requests are the page's own.
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync")
VIEWPORT = {"width": 1280, "height": 900}
PAGE_LOAD_TIMEOUT_MS = 60_000
# MathJax typesets the derivation notebook's long matrices in a few seconds; a minute means it hangs.
MATHJAX_TIMEOUT_MS = 60_000
LOCAL_SCHEMES = ("file:", "data:", "blob:", "about:")
# Untypeset TeX: an environment, SymPy's display prefix, \[ \( delimiters, or $...$ holding a command.
RAW_TEX = re.compile(r"\\begin\{|\$\\displaystyle|\\\[|\\\(|\$[^$\n]*\\[A-Za-z]+[^$\n]*\$")
SNIPPET_CHARS = 60

# Visible text outside code and scripts: a notebook may print TeX source on purpose inside <pre>.
_PAGE_PROBE = """
async () => {
  const frames = document.querySelectorAll('[id^="MathJax-Element-"][id$="-Frame"]').length;
  const texErrors = document.querySelectorAll('.merror, .noError, .MathJax_Error').length;
  const walker = document.createTreeWalker(document.body, NodeFilter.SHOW_TEXT);
  const skip = 'PRE, CODE, SCRIPT, STYLE, TEXTAREA, .jp-InputArea-editor, .MJX_Assistive_MathML';
  const texts = [];
  for (let node = walker.nextNode(); node; node = walker.nextNode()) {
    const parent = node.parentElement;
    if (!parent || parent.closest(skip) || !parent.checkVisibility()) continue;
    texts.push(node.textContent);
  }
  const images = [];
  for (const img of Array.from(document.images)) {
    try { await img.decode(); } catch (e) { /* reported below through naturalWidth */ }
    images.push({src: img.getAttribute('src') || '', complete: img.complete,
                 width: img.naturalWidth, height: img.naturalHeight});
  }
  return {frames, texErrors, text: texts.join(' '), images};
}
"""

_MATHJAX_DONE = "() => new Promise(resolve => window.MathJax.Hub.Queue(() => resolve(true)))"


@dataclass(frozen=True)
class PageCheck:
    """What one page showed in Chromium, offline; :attr:`problems` lists what is wrong."""

    page: str
    console_errors: tuple[str, ...] = ()
    failed_requests: tuple[str, ...] = ()
    blocked_requests: tuple[str, ...] = ()
    loads_mathjax: bool = False
    mathjax_error: str = ""
    math_elements: int = 0
    tex_errors: int = 0
    raw_tex: tuple[str, ...] = ()
    images: int = 0
    broken_images: tuple[str, ...] = ()
    screenshot: str | None = None
    problems: tuple[str, ...] = field(init=False)

    def __post_init__(self):
        found = [f"console error: {e}" for e in self.console_errors]
        found += [f"failed to load: {u}" for u in self.failed_requests]
        found += [f"request to the network (blocked): {u}" for u in self.blocked_requests]
        if self.mathjax_error:
            found.append(self.mathjax_error)
        if self.tex_errors:
            found.append(f"{self.tex_errors} TeX error(s) in typeset math")
        found += [f"raw TeX visible: {s!r}" for s in self.raw_tex]
        found += [f"image not shown: {s}" for s in self.broken_images]
        object.__setattr__(self, "problems", tuple(found))

    @property
    def ok(self) -> bool:
        return not self.problems


def unavailable_reason(executable=CHROMIUM) -> str | None:
    """``None`` if the check can run, else one line saying what is missing."""
    try:
        import playwright.sync_api  # noqa: F401 - optional: playwright
    except ImportError:
        return "the playwright package is not installed"
    if not (Path(executable).is_file() and os.access(executable, os.X_OK)):
        return f"no Chromium at {executable}"
    return None


def _short(url: str) -> str:
    return url if len(url) <= 120 else f"{url[:60]}...({len(url)} chars)"


def _check_one(context, path: Path, screenshot_dir: Path | None) -> PageCheck:
    page = context.new_page()
    errors, failed, blocked = [], [], []
    page.on("console", lambda msg: errors.append(msg.text) if msg.type == "error" else None)
    page.on("pageerror", lambda exc: errors.append(f"uncaught: {exc}"))
    page.on("requestfailed", lambda req: None if not req.url.startswith("file:") else failed.append(_short(req.url)))
    page.on("request", lambda req: None if req.url.startswith(LOCAL_SCHEMES) else blocked.append(_short(req.url)))
    try:
        page.goto(path.resolve().as_uri(), wait_until="load", timeout=PAGE_LOAD_TIMEOUT_MS)
        loads_mathjax = page.evaluate("() => Array.from(document.scripts).some(s => /mathjax/i.test(s.src))")
        mathjax_error = ""
        if loads_mathjax:
            # After "load" the MathJax script ran or failed; only its start-up is still asynchronous.
            if not page.evaluate("() => !!(window.MathJax && window.MathJax.Hub)"):
                mathjax_error = "MathJax did not load"
            else:
                try:
                    page.wait_for_function("() => window.MathJax.isReady === true", timeout=MATHJAX_TIMEOUT_MS)
                    page.evaluate(_MATHJAX_DONE)
                except Exception as exc:  # Playwright's TimeoutError, named in the message
                    mathjax_error = f"MathJax did not finish within {MATHJAX_TIMEOUT_MS / 1000:.0f} s: {exc}"
        probe = page.evaluate(_PAGE_PROBE)
        shot = None
        if screenshot_dir is not None:
            shot = screenshot_dir / (path.stem + ".png")
            page.screenshot(path=str(shot), full_page=True)
    finally:
        page.close()
    text = probe["text"]
    raw = tuple(text[max(m.start() - 10, 0):m.start() + SNIPPET_CHARS].strip()
                for m in list(RAW_TEX.finditer(text))[:5])
    broken = tuple(_short(i["src"]) for i in probe["images"]
                   if not (i["complete"] and i["width"] > 0 and i["height"] > 0))
    return PageCheck(page=path.name, console_errors=tuple(errors), failed_requests=tuple(failed),
                     blocked_requests=tuple(blocked), loads_mathjax=loads_mathjax, mathjax_error=mathjax_error,
                     math_elements=probe["frames"], tex_errors=probe["texErrors"], raw_tex=raw,
                     images=len(probe["images"]), broken_images=broken,
                     screenshot=None if shot is None else str(shot))


def check_pages(pages, screenshot_dir=None, executable=CHROMIUM) -> list[PageCheck]:
    """Load each HTML file of ``pages`` offline in headless Chromium and check it.

    Parameters
    ----------
    pages : iterable of path-like
        Local HTML files.
    screenshot_dir : path-like, optional
        Where to save ``<page stem>.png`` full-page screenshots (created); none if ``None``.
    executable : path-like
        The Chromium binary (default ``/usr/bin/chromium``).

    Returns
    -------
    list of PageCheck
        One per page, in order.
    """
    from playwright.sync_api import sync_playwright  # optional: playwright

    pages = [Path(p) for p in pages]
    missing = [str(p) for p in pages if not p.is_file()]
    if missing:
        raise OutputPathError(f"pages: expected existing HTML files, got missing {missing}")
    reason = unavailable_reason(executable)
    if reason is not None:
        raise OutputPathError(f"executable: expected a Chromium binary, got {reason}")
    shots = None if screenshot_dir is None else Path(screenshot_dir)
    if shots is not None:
        shots.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="flatdesign-chromium-") as profile, sync_playwright() as pw:
        context = pw.chromium.launch_persistent_context(
            profile, executable_path=str(executable), headless=True, args=list(CHROMIUM_FLAGS),
            viewport=VIEWPORT, offline=True)
        try:
            # Only local files load; anything else is aborted before it leaves the machine.
            context.route("**/*", lambda route: route.continue_() if route.request.url.startswith(LOCAL_SCHEMES)
                          else route.abort("blockedbyclient"))
            return [_check_one(context, p, shots) for p in pages]
        finally:
            context.close()


def check_reports(report_dir, screenshot_dir=None, executable=CHROMIUM) -> list[PageCheck]:
    """:func:`check_pages` on every ``*.html`` directly in ``report_dir``, screenshots in ``screenshots/``."""
    report_dir = Path(report_dir)
    pages = sorted(report_dir.glob("*.html"))
    if not pages:
        raise OutputPathError(f"report_dir: expected a directory holding *.html pages, got {report_dir}")
    shots = report_dir / "screenshots" if screenshot_dir is None else screenshot_dir
    return check_pages(pages, shots, executable)


def write_results(checks, path) -> Path:
    """Write the checks as JSON (``ok``, ``problems`` and every field per page), atomically.

    Screenshot paths are written relative to the JSON file's directory where they lie below it,
    so the report directory stays movable.
    """
    path = Path(path)
    pages = []
    for c in checks:
        entry = dict(asdict(c), ok=c.ok)
        if c.screenshot is not None and Path(c.screenshot).resolve().is_relative_to(path.parent.resolve()):
            entry["screenshot"] = Path(c.screenshot).resolve().relative_to(path.parent.resolve()).as_posix()
        pages.append(entry)
    doc = {"ok": all(c.ok for c in checks), "pages": pages}
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    tmp.replace(path)
    return path
