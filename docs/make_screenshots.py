"""Make the report screenshots in docs/ from a fresh ``motorlab demo``.

    python docs/make_screenshots.py            # runs the demo in a temporary folder
    python docs/make_screenshots.py --demo DIR # or uses a demo folder made before

Writes ``docs/report-first-page.png`` (the HTML report's first screen, 1100 px wide, in headless
Chromium) and ``docs/report-boxplots.png`` (the PDF page with seating S1's box plots, rendered by
pdftoppm).  Needs ``chromium`` and ``pdftoppm`` (see the README's apt-get line) and pypdf (in the
``test`` extra).  The participant display frame, ``docs/display-frame.png``, is rendered and
checked pixel by pixel by ``tests/session/test_display.py``
(``MOTORLAB_UPDATE_DOCS=1 python -m pytest tests/session/test_display.py`` rewrites it).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
#: The width the report is designed for (docs/report.md) and the first screen's height.
WIDTH_PX, HEIGHT_PX = 1100, 1400
#: The heading (after its number) of the section whose PDF page becomes report-boxplots.png:
#: its first occurrence is seating S1's.
BOXPLOT_SECTION = "Adaptation rate and steady state"


def tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        sys.exit(f"make_screenshots: '{name}' not found; install it (README: apt-get line)")
    return path


def run_demo(cwd: Path) -> Path:
    """``motorlab demo`` as the README runs it, in ``cwd``; returns the demo folder.

    Run from inside ``cwd`` with the default relative ``--out``, so the report names its
    folders as a user would see them (``motorlab-demo/study``), not a temporary path.
    """
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "MPLBACKEND": "Agg"}
    print("+ motorlab demo", flush=True)
    subprocess.run(
        [sys.executable, "-m", "motorlab.cli.main", "demo"], check=True, cwd=cwd, env=env
    )
    return cwd / "motorlab-demo"


def html_first_screen(html: Path, png: Path, profile: Path) -> None:
    """Screenshot of the report's first screen in headless Chromium."""
    subprocess.run(
        [
            tool("chromium"), "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            "--hide-scrollbars", f"--user-data-dir={profile}",
            f"--window-size={WIDTH_PX},{HEIGHT_PX}", f"--screenshot={png}",
            html.resolve().as_uri(),
        ],
        check=True, capture_output=True, timeout=120,
    )  # fmt: skip


def pdf_page_with(pdf: Path, heading: str) -> int:
    """1-based number of the first PDF page (after the contents) with the numbered ``heading``."""
    import re

    from pypdf import PdfReader

    pattern = re.compile(r"^\d+\.\d+ " + re.escape(heading), re.M)
    pages = PdfReader(pdf).pages
    for number, page in enumerate(pages[1:], start=2):
        if pattern.search(page.extract_text() or ""):
            return number
    sys.exit(f"make_screenshots: no page of {pdf} has the heading '{heading}'")


def pdf_page(pdf: Path, number: int, png: Path) -> None:
    """Render one PDF page to PNG, 1100 px wide, with pdftoppm."""
    stem = png.with_suffix("")
    subprocess.run(
        [tool("pdftoppm"), "-f", str(number), "-l", str(number), "-scale-to-x", str(WIDTH_PX),
         "-scale-to-y", "-1", "-png", "-singlefile", str(pdf), str(stem)],
        check=True, capture_output=True, timeout=120,
    )  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--demo", type=Path, help="an existing 'motorlab demo' folder")
    parser.add_argument("--out", type=Path, default=DOCS, help="where the PNGs go (docs/)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="motorlab-screenshots-") as tmp:
        demo = args.demo or run_demo(Path(tmp))
        first = args.out / "report-first-page.png"
        html_first_screen(demo / "report.html", first, Path(tmp) / "profile")
        print("wrote", first)
        number = pdf_page_with(demo / "report.pdf", BOXPLOT_SECTION)
        boxplots = args.out / "report-boxplots.png"
        pdf_page(demo / "report.pdf", number, boxplots)
        print(f"wrote {boxplots} (PDF page {number})")


if __name__ == "__main__":
    main()
