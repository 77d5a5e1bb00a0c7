"""Check results/report.html: every result embedded and decodable, every figure rendered.

Usage (after ``snakemake --report results/report.html``)::

    .venv/bin/python workflow/scripts/check_report.py results/report.html \\
        --expect-dir results/figures --expect-dir results/tables [--no-browser]

Every ``.png`` in an ``--expect-dir`` and every ``.csv``/``.html`` table must be a result
of the report. Without ``--no-browser`` the report is also opened in headless
Chromium (``$CHROMIUM`` or ``chromium`` on PATH; skipped with a note when absent
unless ``--require-browser``). Exit status 1 when a check fails. The logic is
:mod:`carfuse.plots.report_check`.
"""

import argparse
import sys
from pathlib import Path

from carfuse.plots.report_check import browser_check, check_report_html, find_chromium


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("report", type=Path)
    ap.add_argument("--expect-dir", type=Path, action="append", default=[])
    ap.add_argument("--no-browser", action="store_true")
    ap.add_argument("--require-browser", action="store_true")
    ap.add_argument("--screenshot-dir", type=Path, default=None)
    args = ap.parse_args(argv)
    expected = sorted(
        p.name
        for d in args.expect_dir
        for p in d.iterdir()
        if p.suffix in (".png", ".csv", ".html") and not p.name.startswith(".")
    )
    chk = check_report_html(args.report, expected)
    if not args.no_browser:
        if find_chromium() is None:
            if args.require_browser:
                chk.problems.append("no chromium found and --require-browser given")
            else:
                print("note: no chromium found; browser checks skipped", file=sys.stderr)
        else:
            browser_check(chk, screenshot_dir=args.screenshot_dir)
    n_img = sum(1 for r in chk.results.values() if str(r.get("mime")).startswith("image/"))
    print(
        f"{args.report}: {len(chk.results)} results ({n_img} images), "
        f"{len(expected)} expected, {len(chk.problems)} problems"
    )
    if "rendered" in chk.browser:
        ok = sum(chk.browser["rendered"].values())
        print(f"browser: {ok} of {len(chk.browser['rendered'])} images rendered")
    for p in chk.problems:
        print(f"PROBLEM: {p}")
    return 0 if chk.ok else 1


if __name__ == "__main__":
    sys.exit(main())
