"""Check a Snakemake HTML report: every result embedded, every image decodable and rendered.

The report of ``snakemake --report results/report.html`` is one self-contained page:
a React app whose results live in an inline script ``var results = {...};`` with
each file as a ``data:`` URI. Two levels of checks:

:func:`check_report_html` (no browser)
    the results are all embedded (``data:`` URIs that decode), every image decodes
    with Pillow and is not blank, every expected file is in the report, and nothing
    in the page refers to a file outside it (no broken references).
:func:`browser_check` (headless Chromium)
    the page loads and the app renders its menu (the DOM after the scripts ran
    holds every category); the app's own image view shows each image result with
    a non-zero natural size; and a screenshot of every image result, drawn by the
    browser from the report's own data URIs, is not blank cell by cell.
"""

from __future__ import annotations

import base64
import io
import json
import os
import re
import shutil
import subprocess
import tempfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import unquote_to_bytes

import numpy as np

from carfuse.plots.style import PlotInputError

__all__ = [
    "ReportCheck",
    "parse_report",
    "decode_data_uri",
    "image_is_blank",
    "check_report_html",
    "find_chromium",
    "chromium_command",
    "browser_check",
]

_SCRIPT_RE = {
    name: re.compile(r'<script id="' + name + r'">\s*var \w+ = (.*?);\s*</script>', re.S)
    for name in ("results", "categories")
}
_BLOCK_RE = re.compile(r"<(script|style)\b[^>]*>.*?</\1>", re.S | re.I)
_DESC_RE = re.compile(r'<script id="workflow-desc">\s*var workflow_desc = (.*?);\s*</script>', re.S)
_ATTR_RE = re.compile(r"""\b(?:src|href)\s*=\s*["']([^"']*)["']""", re.I)
_OK_URL = re.compile(r"^(data:|https?:|mailto:|javascript:|#|$)", re.I)


@dataclass
class ReportCheck:
    """Outcome of a check: ``problems`` empty means the report passed.

    Attributes
    ----------
    path : Path
    results : dict
        Result path → ``{"name", "mime", "bytes", "width", "height"}``.
    categories : dict
        Category → subcategory → list of result paths.
    problems : list of str
    browser : dict
        Filled by :func:`browser_check`.
    """

    path: Path
    results: dict[str, dict[str, Any]] = field(default_factory=dict)
    categories: dict[str, Any] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)
    browser: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.problems


def parse_report(path: str | os.PathLike) -> tuple[str, dict, dict]:
    """The page text, its ``results`` and its ``categories`` objects.

    Raises
    ------
    PlotInputError
        When the file is missing or is not a Snakemake HTML report.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise PlotInputError(f"{p}: report not found") from exc
    out = []
    for name, rx in _SCRIPT_RE.items():
        m = rx.search(text)
        if m is None:
            raise PlotInputError(
                f'{p}: no <script id="{name}"> block; not a Snakemake HTML report '
                "(a .zip report is not supported here)"
            )
        try:
            out.append(json.loads(m.group(1)))
        except json.JSONDecodeError as exc:
            raise PlotInputError(f"{p}: the {name} block is not valid JSON ({exc.msg})") from exc
    return text, out[0], out[1]


def decode_data_uri(uri: str) -> tuple[str, bytes]:
    """(mime type, bytes) of a ``data:`` URI (base64 or percent-encoded)."""
    if not uri.startswith("data:") or "," not in uri:
        raise PlotInputError(f"not a data: URI: {uri[:60]!r}")
    head, payload = uri[5:].split(",", 1)
    parts = head.split(";")
    mime = parts[0] or "text/plain"
    if "base64" in parts[1:]:
        return mime, base64.b64decode(payload, validate=True)
    return mime, unquote_to_bytes(payload)


def image_is_blank(arr: np.ndarray, min_fraction: float = 0.005) -> bool:
    """Whether an RGB(A) image is (nearly) one colour.

    A pixel counts as ink when it differs from the image's most common colour by
    more than 24/255 in any channel; the image is blank when fewer than
    ``min_fraction`` of its pixels are ink (a figure has axes, ticks and text,
    several percent of its area).
    """
    a = np.asarray(arr)
    if a.ndim == 2:
        a = a[:, :, None]
    a = a[:, :, :3].astype(np.int16)
    flat = a.reshape(-1, a.shape[2])
    # The most common colour, from the channels packed into one integer: a 1-D
    # unique is ~100x faster than np.unique(axis=0) (which sorts row views) and
    # orders colours the same way, so ties resolve to the same colour.
    code = np.zeros(flat.shape[0], dtype=np.int64)
    for c in range(flat.shape[1]):
        code = (code << 16) | flat[:, c].astype(np.int64)
    vals, first, counts = np.unique(code, return_index=True, return_counts=True)
    bg = flat[first[np.argmax(counts)]]
    ink = np.any(np.abs(flat - bg) > 24, axis=1)
    return bool(ink.mean() < min_fraction)


def _decode_image(data: bytes) -> np.ndarray:
    from PIL import Image  # Pillow ships with matplotlib

    with Image.open(io.BytesIO(data)) as im:
        im.load()
        return np.asarray(im.convert("RGB"))


def check_report_html(
    path: str | os.PathLike, expected: Iterable[str] = (), min_ink: float = 0.005
) -> ReportCheck:
    """Check the report without a browser (see the module docstring).

    Parameters
    ----------
    path : path-like
        The report (``.html``).
    expected : iterable of str
        File names (e.g. ``fig05_steer_current.png``) that must be results.
    min_ink : float
        See :func:`image_is_blank`.
    """
    text, results, categories = parse_report(path)
    chk = ReportCheck(Path(path), categories=categories)
    if not results:
        chk.problems.append("the report has no results")
    for rpath, r in sorted(results.items()):
        uri = r.get("data_uri") or ""
        info: dict[str, Any] = {"name": r.get("name"), "mime": r.get("mime_type")}
        try:
            mime, data = decode_data_uri(uri)
        except (PlotInputError, ValueError) as exc:
            chk.problems.append(f"{rpath}: not embedded ({exc})")
            continue
        info["bytes"] = len(data)
        if not data:
            chk.problems.append(f"{rpath}: embedded file is empty")
        if mime.startswith("image/") and mime != "image/svg+xml":
            try:
                arr = _decode_image(data)
            except Exception as exc:  # Pillow raises several types for bad images
                chk.problems.append(f"{rpath}: image does not decode ({exc})")
                continue
            info["height"], info["width"] = arr.shape[:2]
            if image_is_blank(arr, min_ink):
                chk.problems.append(f"{rpath}: image is blank")
        for m in _ATTR_RE.finditer(r.get("caption") or ""):
            if not _OK_URL.match(m.group(1)):
                chk.problems.append(f"{rpath}: caption refers to {m.group(1)!r}")
        chk.results[rpath] = info
    names = {Path(p).name for p in results} | {str(r.get("name")) for r in results.values()}
    for e in expected:
        if e not in names:
            chk.problems.append(f"expected result {e!r} is not in the report")
    # the markup (outside the inlined scripts and styles) and the rendered workflow
    # description must not load anything from disk
    markup = _BLOCK_RE.sub("", text)
    desc = _DESC_RE.search(text)
    if desc is not None:
        markup += json.loads(desc.group(1))
    for m in _ATTR_RE.finditer(markup):
        if not _OK_URL.match(m.group(1)):
            chk.problems.append(f"page refers to an external file {m.group(1)!r}")
    listed = {p for subs in categories.values() for paths in subs.values() for p in paths}
    for p in sorted(listed - set(results)):
        chk.problems.append(f"category lists {p!r} but the report has no such result")
    return chk


def find_chromium() -> str | None:
    """Path of a Chromium/Chrome executable on ``PATH`` (``$CHROMIUM`` first), or None."""
    env = os.environ.get("CHROMIUM")
    if env and shutil.which(env):
        return shutil.which(env)
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        found = shutil.which(name)
        if found:
            return found
    return None


def chromium_command(chromium: str, user_data_dir: str | os.PathLike) -> list[str]:
    """Headless Chromium flags: no sandbox (root in containers), no network side traffic."""
    return [
        chromium,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--hide-scrollbars",
        f"--user-data-dir={os.fspath(user_data_dir)}",
    ]


# Injected at the end of a copy of the report: step the app through every image
# result (its own view, app.setView as the result buttons do), record what the
# rendered <img> says, and write the record into the DOM for --dump-dom.
_PROBE_JS = r"""
<script>
window.addEventListener("load", function () {
  setTimeout(async function () {
    const out = {app: typeof app !== "undefined", images: {}};
    const text = document.getElementById("app") ? document.getElementById("app").innerText : "";
    out.menu_text = text;
    for (const [path, r] of Object.entries(results)) {
      if (!String(r.mime_type).startsWith("image/")) continue;
      app.setView({content: "img", contentPath: r.data_uri, resultPath: path});
      let img = null;
      for (let k = 0; k < 100 && !img; k++) {
        await new Promise(res => setTimeout(res, 20));
        img = Array.from(document.querySelectorAll("#app img")).find(i => i.src === r.data_uri);
      }
      if (!img) { out.images[path] = {found: false}; continue; }
      // img.decode() never settles under --virtual-time-budget: poll `complete`
      for (let k = 0; k < 100 && !img.complete; k++) {
        await new Promise(res => setTimeout(res, 20));
      }
      out.images[path] = {
        found: true, complete: img.complete, w: img.naturalWidth, h: img.naturalHeight
      };
    }
    const pre = document.createElement("pre");
    pre.id = "carfuse-probe";
    pre.textContent = JSON.stringify(out);
    document.body.appendChild(pre);
  }, 300);
});
</script>
"""

_CELL_W, _CELL_H, _COLS = 420, 280, 4


def _gallery_js(n: int) -> str:
    return (
        "<script>\nwindow.addEventListener('load', function () {\n"
        "  const g = document.createElement('div');\n"
        "  g.style.cssText = 'position:absolute;left:0;top:0;z-index:99999;background:#fff;"
        f"width:{_COLS * _CELL_W}px;height:{-(-n // _COLS) * _CELL_H}px';\n"
        "  const imgs = Object.values(results)"
        ".filter(r => String(r.mime_type).startsWith('image/'))"
        ".sort((a, b) => a.name < b.name ? -1 : 1);\n"
        "  imgs.forEach(function (r, i) {\n"
        "    const im = document.createElement('img');\n"
        "    im.src = r.data_uri;\n"
        f"    im.style.cssText = 'position:absolute;object-fit:contain;width:{_CELL_W - 10}px;"
        f"height:{_CELL_H - 10}px;left:' + ((i % {_COLS}) * {_CELL_W} + 5) + 'px;top:' +"
        f" (Math.floor(i / {_COLS}) * {_CELL_H} + 5) + 'px';\n"
        "    g.appendChild(im);\n  });\n"
        "  document.body.innerHTML = '';\n  document.body.style.margin = '0';\n"
        "  document.body.appendChild(g);\n});\n</script>\n"
    )


def _inject(page: str, script: str) -> str:
    # the last </body>: the inlined libraries contain the string "</body>" too
    head, tag, tail = page.rpartition("</body>")
    return head + script + tag + tail


def _run(cmd: Sequence[str], timeout: float) -> subprocess.CompletedProcess:
    return subprocess.run(list(cmd), capture_output=True, text=True, timeout=timeout, check=False)


def browser_check(
    chk: ReportCheck,
    chromium: str | None = None,
    screenshot_dir: str | os.PathLike | None = None,
    timeout: float = 120.0,
    min_ink: float = 0.005,
) -> ReportCheck:
    """Open the report in headless Chromium and add what fails to ``chk.problems``.

    Parameters
    ----------
    chk : ReportCheck
        From :func:`check_report_html` (its results say which images to expect).
    chromium : str, optional
        Executable; default :func:`find_chromium`.
    screenshot_dir : path-like, optional
        Keep the screenshots here (``report_landing.png``, ``report_gallery.png``).
    timeout : float
        Seconds per browser run.
    min_ink : float
        See :func:`image_is_blank`.

    Raises
    ------
    FileNotFoundError
        When no Chromium is found.
    """
    exe = chromium or find_chromium()
    if exe is None:
        raise FileNotFoundError("no chromium executable found (install Debian's 'chromium')")
    images = sorted(
        (p for p, r in chk.results.items() if str(r.get("mime", "")).startswith("image/")),
        key=lambda p: str(chk.results[p]["name"]),
    )
    src = chk.path.read_text(encoding="utf-8")
    if "</body>" not in src:
        chk.problems.append("report has no </body>")
        return chk
    with tempfile.TemporaryDirectory(prefix="carfuse-report-check-") as tmp:
        tmpd = Path(tmp)
        shots = Path(screenshot_dir) if screenshot_dir is not None else tmpd
        shots.mkdir(parents=True, exist_ok=True)
        _probe_app(chk, exe, src, images, tmpd, timeout)
        # 2. the landing page as a user sees it
        landing = shots / "report_landing.png"
        cmd = [
            *chromium_command(exe, tmpd / "profile2"),
            "--virtual-time-budget=5000",
            f"--screenshot={landing}",
            "--window-size=1400,900",
            chk.path.resolve().as_uri(),
        ]
        _run(cmd, timeout)
        if not landing.is_file():
            chk.problems.append("browser: no screenshot of the landing page")
        elif image_is_blank(_decode_image(landing.read_bytes()), min_ink):
            chk.problems.append("browser: the landing page is blank")
        if images:
            _check_gallery(chk, exe, src, images, (tmpd, shots), timeout, min_ink)
    return chk


def _probe_app(chk: ReportCheck, exe: str, src: str, images, tmpd: Path, timeout: float) -> None:
    """The app itself: menu rendered, each image shown by the app's image view.

    Runs the report with a probe script injected (``--dump-dom``) and adds what fails to
    ``chk.problems``; the probe's record goes to ``chk.browser["probe"]``.
    """
    import html as _html

    probe = tmpd / "probe.html"
    probe.write_text(_inject(src, _PROBE_JS), encoding="utf-8")
    budget = 5000 + 300 * len(images)
    cmd = [
        *chromium_command(exe, tmpd / "profile1"),
        f"--virtual-time-budget={budget}",
        "--dump-dom",
        probe.as_uri(),
    ]
    res = _run(cmd, timeout)
    m = re.search(r'<pre id="carfuse-probe">(.*?)</pre>', res.stdout, re.S)
    if m is None:
        chk.problems.append(f"browser: the report's scripts did not finish (rc {res.returncode})")
        return
    rec = json.loads(_html.unescape(m.group(1)))
    chk.browser["probe"] = rec
    if not rec.get("app"):
        chk.problems.append("browser: the report app did not start")
    for cat in chk.categories:
        if cat not in rec.get("menu_text", ""):
            chk.problems.append(f"browser: category {cat!r} not in the rendered menu")
    for p in images:
        r = rec["images"].get(p, {})
        if not (r.get("found") and r.get("w", 0) > 0 and r.get("h", 0) > 0):
            chk.problems.append(f"browser: the app's view of {p} did not render ({r})")


def _check_gallery(chk: ReportCheck, exe, src, images, dirs, timeout, min_ink) -> None:
    """Every image, drawn by the browser from the report's data URIs, cell by cell.

    ``dirs``: (temporary folder, screenshot folder). A blank cell is a problem;
    ``chk.browser["rendered"]`` maps each image to whether it showed.
    """
    tmpd, shots = dirs
    gal = tmpd / "gallery.html"
    gal.write_text(_inject(src, _gallery_js(len(images))), encoding="utf-8")
    shot = shots / "report_gallery.png"
    rows = -(-len(images) // _COLS)
    cmd = [
        *chromium_command(exe, tmpd / "profile3"),
        "--virtual-time-budget=8000",
        f"--screenshot={shot}",
        f"--window-size={_COLS * _CELL_W},{rows * _CELL_H}",
        gal.as_uri(),
    ]
    _run(cmd, timeout)
    if not shot.is_file():
        chk.problems.append("browser: no screenshot of the image gallery")
        return
    arr = _decode_image(shot.read_bytes())
    cells = {}
    for i, p in enumerate(images):
        r0, c0 = (i // _COLS) * _CELL_H, (i % _COLS) * _CELL_W
        cell = arr[r0 + 5 : r0 + _CELL_H - 5, c0 + 5 : c0 + _CELL_W - 5]
        blank = cell.size == 0 or image_is_blank(cell, min_ink)
        cells[p] = not blank
        if blank:
            chk.problems.append(f"browser: {p} rendered blank in the screenshot")
    chk.browser["rendered"] = cells
