"""The built book (``book/_build/html``) as a reader sees it: every page opened in
headless Chromium at a desktop's and a phone's viewport, a full-page screenshot of each
(``book/_build/screens/<page>-<width>.png``) and the layout defects measured there.

:func:`collect` drives the browser and returns a :class:`Measure` per page and
viewport; the checks (:func:`tally_defects`, :func:`width_defects`,
:func:`verdict_cell_defects`, :func:`image_defects`, :func:`machine_path_defects`) are
pure functions of a measure, one line per defect naming its page and viewport, so that
they are tested without a browser. ``python -m rse.book_check [html_dir]`` (``make
book-check``) prints the defects and exits 1 if there are any.

The browser is Debian's Chromium (``apt-get install -y chromium``) driven by Playwright
from ``environment-book.lock``: Playwright's own browser download cannot work here."""

from __future__ import annotations

import base64
import io
import shutil
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING
from urllib.parse import unquote, urlparse

from rse.book import MACHINE_PATH, MACHINE_PATHS

if TYPE_CHECKING:  # Playwright is installed for book-check only (environment-book.lock)
    from playwright.sync_api import Browser, Page, Playwright

#: the viewports every page is measured at: (width, height) in CSS pixels
DESKTOP = (1400, 900)
PHONE = (390, 844)
VIEWPORTS = (DESKTOP, PHONE)
#: the pixel of rounding a layout may be off by (subpixel widths, borders)
TOLERANCE = 1.0
#: an image shown at less than this share of its natural width is too shrunk to read
MIN_IMAGE_SCALE = 0.6
#: the smallest text a figure may show at its displayed size, in CSS pixels
MIN_TEXT_PX = 8.0
#: pages that are not the book's text (Sphinx's search and indices)
SKIPPED_PAGES = {"search.html", "genindex.html", "py-modindex.html"}
#: folders of the build that hold assets, not pages
ASSET_DIRS = {"_static", "_sources", "_images", "_downloads"}
#: raster images (an SVG scales without loss, so its display size is not checked)
RASTER = (".png", ".jpg", ".jpeg", ".gif", ".webp")
#: what to do where the browser is missing
INSTALL = (
    "book-check needs Chromium and Playwright: `apt-get install -y chromium` (as root) and "
    "`.venv/bin/pip install --require-hashes -r environment-book.lock` (make book-check does both)"
)


@dataclass(frozen=True)
class ImageMeasure:
    """An ``img`` as displayed: its source, natural and displayed widths (CSS px), and,
    where the PNG records them in its text chunks, the smallest font size it was drawn
    with (points) and its dots per inch."""

    src: str
    natural_width: float
    width: float
    min_font_pt: float | None = None
    dpi: float | None = None


@dataclass(frozen=True)
class VerdictCell:
    """A table cell that holds a verdict badge: its row (the row's first cell, as text),
    its left and right edges, and the edges of its nearest horizontally scrollable
    ancestor (``overflow-x: auto|scroll``), ``None`` where it has none; page coordinates
    at no scroll, CSS px."""

    row: str
    left: float
    right: float
    box_left: float | None = None
    box_right: float | None = None


@dataclass(frozen=True)
class Measure:
    """One page at one viewport: what the checks read.

    ``scroll_width`` is ``document.documentElement.scrollWidth``; ``overflowing`` names
    the outermost elements that stick out past the viewport's right edge (for the
    message); ``tally_bottom`` and ``badge_bottom`` are the bottoms of the first element
    holding a verdict badge (``span.verdict``) and of that badge, ``None`` where the page
    has none; ``text`` is the page's visible text (``innerText``)."""

    page: str
    width: int
    height: int
    scroll_width: float
    overflowing: tuple[str, ...] = ()
    tally_bottom: float | None = None
    badge_bottom: float | None = None
    verdict_cells: tuple[VerdictCell, ...] = ()
    images: tuple[ImageMeasure, ...] = ()
    text: str = ""

    @property
    def where(self) -> str:
        """The page and viewport, as every defect line starts."""
        return f"{self.page} @{self.width}x{self.height}"


def tally_defects(m: Measure) -> list[str]:
    """On ``intro.html`` at the desktop viewport: the scoreboard's tally (the first
    element with a verdict badge) and its first badge end within the first screen."""
    if m.page != "intro.html" or (m.width, m.height) != DESKTOP:
        return []
    if m.tally_bottom is None or m.badge_bottom is None:
        return [f"{m.where}: no verdict badge (the scoreboard's tally) on the page"]
    out = []
    if m.tally_bottom > m.height + TOLERANCE:
        out.append(
            f"{m.where}: the scoreboard's tally ends at {m.tally_bottom:.0f} px, "
            f"below the first screen ({m.height} px)"
        )
    if m.badge_bottom > m.height + TOLERANCE:
        out.append(
            f"{m.where}: the first verdict badge ends at {m.badge_bottom:.0f} px, "
            f"below the first screen ({m.height} px)"
        )
    return out


def width_defects(m: Measure) -> list[str]:
    """At the phone viewport: the page is no wider than the screen (no sideways scroll
    of the whole page)."""
    if m.width != PHONE[0] or m.scroll_width <= m.width + TOLERANCE:
        return []
    culprits = f": sticks out: {', '.join(m.overflowing)}" if m.overflowing else ""
    return [
        f"{m.where}: the page is {m.scroll_width:.0f} px wide, wider than the "
        f"{m.width} px screen{culprits}"
    ]


def verdict_cell_defects(m: Measure) -> list[str]:
    """At the phone viewport: every table row's verdict cell is on the screen, or inside
    a horizontally scrollable box of its own that fits the screen (a reader scrolls the
    table, not the page)."""
    if m.width != PHONE[0]:
        return []
    out = []
    for cell in m.verdict_cells:
        if cell.left >= -TOLERANCE and cell.right <= m.width + TOLERANCE:
            continue
        if (
            cell.box_left is not None
            and cell.box_right is not None
            and cell.box_left >= -TOLERANCE
            and cell.box_right <= m.width + TOLERANCE
        ):
            continue
        out.append(
            f"{m.where}: the verdict of row {cell.row[:60]!r} lies off the screen "
            f"({cell.left:.0f}-{cell.right:.0f} px) and its table does not scroll in a box "
            "of its own"
        )
    return out


def image_defects(m: Measure) -> list[str]:
    """Every raster image is shown at no less than :data:`MIN_IMAGE_SCALE` of its natural
    width, and, where the PNG records its smallest font (``min_font_pt``) and ``dpi``,
    its smallest text is no smaller than :data:`MIN_TEXT_PX` on screen."""
    out = []
    for image in m.images:
        name = Path(urlparse(image.src).path).name if not image.src.startswith("data:") else ""
        name = name or image.src[:40]
        if image.natural_width <= 0:
            out.append(f"{m.where}: image {name} does not load")
            continue
        scale = image.width / image.natural_width
        if name.lower().endswith(RASTER) and scale < MIN_IMAGE_SCALE:
            out.append(
                f"{m.where}: image {name} is shown at {scale:.0%} of its natural width "
                f"({image.width:.0f} of {image.natural_width:.0f} px; at least "
                f"{MIN_IMAGE_SCALE:.0%})"
            )
        if image.min_font_pt is not None and image.dpi is not None:
            text_px = image.min_font_pt / 72 * image.dpi * scale
            if text_px < MIN_TEXT_PX:
                out.append(
                    f"{m.where}: image {name}'s smallest text ({image.min_font_pt:g} pt at "
                    f"{image.dpi:g} dpi) is {text_px:.1f} px on screen (at least "
                    f"{MIN_TEXT_PX:g} px)"
                )
    return out


def machine_path_defects(m: Measure) -> list[str]:
    """The visible text names no machine's folder (the rule of
    :func:`rse.book.html_defects`: :data:`rse.book.MACHINE_PATHS` and
    :data:`rse.book.MACHINE_PATH`)."""
    shown = [path for path in MACHINE_PATHS if path in m.text]
    shown += [p for p in MACHINE_PATH.findall(m.text) if not any(s in p for s in shown)]
    return [f"{m.where}: shows the machine's path {path}" for path in dict.fromkeys(shown)]


CHECKS = (tally_defects, width_defects, verdict_cell_defects, image_defects, machine_path_defects)


def defects(measures: Iterable[Measure]) -> list[str]:
    """Every check of :data:`CHECKS` on every measure, in order."""
    return [line for m in measures for check in CHECKS for line in check(m)]


def pages(html_dir: Path) -> list[Path]:
    """The book's pages under ``html_dir``: every ``*.html`` but the search and index
    pages, the build's asset folders and redirects (``index.html`` points at the intro)."""
    out = []
    for page in sorted(Path(html_dir).rglob("*.html")):
        rel = page.relative_to(html_dir)
        if rel.name in SKIPPED_PAGES or ASSET_DIRS & set(rel.parts[:-1]):
            continue
        if 'http-equiv="refresh"' in page.read_text(errors="replace").lower():
            continue
        out.append(page)
    return out


def screen_name(page: str, width: int) -> str:
    """The screenshot's file name of ``page`` (relative to the book) at ``width``."""
    return f"{page.removesuffix('.html').replace('/', '__')}-{width}.png"


def png_font_record(data: bytes) -> tuple[float | None, float | None]:
    """The smallest font size (points) and the dpi a PNG was drawn with, from its text
    chunks ``min_font_pt`` and ``dpi`` (the dpi falls back on the ``pHYs`` chunk that
    matplotlib writes); ``None`` for what it does not record or for a file that is no
    PNG."""
    from PIL import Image

    def number(value: object) -> float | None:
        try:
            return float(value)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            return None

    try:
        with Image.open(io.BytesIO(data)) as image:
            text = dict(getattr(image, "text", {}) or {})
            phys = image.info.get("dpi")
    except Exception:  # not an image PIL reads
        return None, None
    dpi = number(text.get("dpi"))
    if dpi is None and phys:
        dpi = number(phys[0])
    return number(text.get("min_font_pt")), dpi


def _image_bytes(src: str) -> bytes | None:
    """The bytes of an image's source: a local file (``file:`` URL) or a ``data:`` URI."""
    if src.startswith("data:") and ";base64," in src:
        return base64.b64decode(src.split(";base64,", 1)[1])
    url = urlparse(src)
    if url.scheme == "file":
        path = Path(unquote(url.path))
        return path.read_bytes() if path.is_file() else None
    return None


#: waits for what changes the layout after ``load``: fonts, MathJax and every image
#: (lazy ones made eager, so that a figure below the fold has its natural size)
_SETTLE = """async () => {
  for (const img of document.images) img.loading = 'eager';
  await Promise.all([...document.images].map(i => i.decode().catch(() => null)));
  await document.fonts.ready;
  if (window.MathJax && MathJax.startup && MathJax.startup.promise) {
    await MathJax.startup.promise;
  }
}"""

#: the measurements of :class:`Measure`, page coordinates at no scroll
_MEASURE = """(vw) => {
  const x = window.scrollX, y = window.scrollY;
  const shown = el => {
    const r = el.getBoundingClientRect();
    return r.width > 0 && r.height > 0 && getComputedStyle(el).visibility !== 'hidden';
  };
  const label = el => el.tagName.toLowerCase() + (el.id ? '#' + el.id : '')
    + [...el.classList].slice(0, 2).map(c => '.' + c).join('');
  const ancestors = function* (el) {
    for (let a = el.parentElement; a && a !== document.body; a = a.parentElement) yield a;
  };
  const scrollBox = el => {
    for (const a of ancestors(el)) {
      if (['auto', 'scroll'].includes(getComputedStyle(a).overflowX)) return a;
    }
    return null;
  };
  const clipped = el => [...ancestors(el)].some(a => getComputedStyle(a).overflowX !== 'visible');
  const sticksOut = el => el.getBoundingClientRect().right + x > vw + 1;
  const block = el => {
    while (el.parentElement && getComputedStyle(el).display.startsWith('inline')) {
      el = el.parentElement;
    }
    return el;
  };
  const quote = el => JSON.stringify(el.textContent.trim().replace(/\\s+/g, ' ').slice(0, 40));
  const overflowing = new Map();
  const add = (el, right) => {
    const key = label(el) + ' ' + quote(el);
    overflowing.set(key, Math.max(overflowing.get(key) || 0, Math.round(right + x)));
  };
  for (const el of document.body.querySelectorAll('*')) {
    if (!shown(el) || !sticksOut(el) || clipped(el)) continue;
    const p = el.parentElement;
    if (p && p !== document.body && shown(p) && sticksOut(p)) continue;
    add(el, el.getBoundingClientRect().right);
  }
  // text that runs out of its box (a long word, a path) leaves the box's own edges inside
  const walker = document.createTreeWalker(document.body, NodeFilter.SHOW_TEXT);
  for (let n = walker.nextNode(); n; n = walker.nextNode()) {
    const el = n.parentElement;
    if (!el || !n.textContent.trim() || !shown(el)) continue;
    if (getComputedStyle(el).overflowX !== 'visible' || clipped(el)) continue;
    const range = document.createRange();
    range.selectNodeContents(n);
    const right = range.getBoundingClientRect().right;
    if (right + x > vw + 1 && !sticksOut(block(el))) add(block(el), right);
  }
  const badge = document.querySelector('span.verdict');
  let tally = badge && badge.parentElement;
  while (tally && getComputedStyle(tally).display.startsWith('inline')) tally = tally.parentElement;
  const cells = [...document.querySelectorAll('td, th')]
    .filter(c => c.querySelector('span.verdict') && shown(c))
    .map(c => {
      const r = c.getBoundingClientRect(), box = scrollBox(c);
      const b = box && box.getBoundingClientRect(), row = c.closest('tr');
      return {
        row: row && row.cells.length ? row.cells[0].innerText.trim().split('\\n')[0] : '',
        left: r.left + x, right: r.right + x,
        box_left: b ? b.left + x : null, box_right: b ? b.right + x : null,
      };
    });
  const images = [...document.images].filter(shown).map(i => ({
    src: i.currentSrc || i.src, natural_width: i.naturalWidth,
    width: i.getBoundingClientRect().width,
  }));
  return {
    scroll_width: document.documentElement.scrollWidth,
    overflowing: [...overflowing].sort((a, b) => b[1] - a[1]).slice(0, 3)
      .map(([what, right]) => what + ' (right edge ' + right + ' px)'),
    tally_bottom: tally ? tally.getBoundingClientRect().bottom + y : null,
    badge_bottom: badge ? badge.getBoundingClientRect().bottom + y : null,
    verdict_cells: cells, images: images, text: document.body.innerText,
  };
}"""


def measure(page: Page, name: str, width: int, height: int) -> Measure:
    """The :class:`Measure` of the page loaded in ``page`` (a Playwright page at a
    ``width`` × ``height`` viewport), named ``name``; the figures' font records are
    read from their PNGs (:func:`png_font_record`)."""
    page.evaluate(_SETTLE)
    raw = page.evaluate(_MEASURE, width)
    images = []
    for image in raw["images"]:
        data = _image_bytes(image["src"])
        font_pt, dpi = png_font_record(data) if data else (None, None)
        images.append(ImageMeasure(**image, min_font_pt=font_pt, dpi=dpi))
    return Measure(
        page=name,
        width=width,
        height=height,
        scroll_width=raw["scroll_width"],
        overflowing=tuple(raw["overflowing"]),
        tally_bottom=raw["tally_bottom"],
        badge_bottom=raw["badge_bottom"],
        verdict_cells=tuple(VerdictCell(**cell) for cell in raw["verdict_cells"]),
        images=tuple(images),
        text=raw["text"],
    )


def browser_missing() -> str | None:
    """Why the browser cannot run here (:data:`INSTALL`), or ``None``."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return INSTALL
    return None if shutil.which("chromium") else INSTALL


def launch(playwright: Playwright) -> Browser:
    """Debian's Chromium, headless, through ``playwright`` (a started sync Playwright)."""
    return playwright.chromium.launch(
        executable_path=shutil.which("chromium"), args=["--no-sandbox"]
    )


def collect(
    html_dir: Path, screens: Path, viewports: Sequence[tuple[int, int]] = VIEWPORTS
) -> list[Measure]:
    """Open every page of :func:`pages` at every viewport, one at a time: its full-page
    screenshot to ``screens`` (:func:`screen_name`) and its :class:`Measure` (taken
    before the screenshot, which resizes the viewport)."""
    from playwright.sync_api import sync_playwright

    html_dir = Path(html_dir).resolve()
    screens.mkdir(parents=True, exist_ok=True)
    measures = []
    with sync_playwright() as p:
        browser = launch(p)
        try:
            for width, height in viewports:
                context = browser.new_context(viewport={"width": width, "height": height})
                page = context.new_page()
                for path in pages(html_dir):
                    name = path.relative_to(html_dir).as_posix()
                    page.goto(path.as_uri(), wait_until="load", timeout=60_000)
                    measures.append(measure(page, name, width, height))
                    page.screenshot(path=screens / screen_name(name, width), full_page=True)
                context.close()
        finally:
            browser.close()
    return measures


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m rse.book_check [html_dir]``: print every defect of the built book
    (default ``book/_build/html``) and where its screenshots are; 1 if there are any
    defects, 2 where the browser or the book is missing, else 0."""
    args = list(sys.argv[1:] if argv is None else argv)
    html_dir = Path(args[0] if args else "book/_build/html")
    if why := browser_missing():
        print(f"error: {why}", file=sys.stderr)
        return 2
    if not html_dir.is_dir() or not pages(html_dir):
        print(f"error: no built book in {html_dir}: run `make pages` first", file=sys.stderr)
        return 2
    screens = html_dir.parent / "screens"
    try:
        measures = collect(html_dir, screens)
    except Exception as e:  # Chromium that does not start (a missing library)
        if "launch" not in str(e).lower():
            raise
        print(
            f"error: Chromium did not start ({str(e).splitlines()[0]}); {INSTALL}", file=sys.stderr
        )
        return 2
    found = defects(measures)
    print(*found, sep="\n")
    count = len({m.page for m in measures})
    print(f"book-check: {count} pages at {len(VIEWPORTS)} viewports, {len(found)} defect(s)")
    print(f"book-check: screenshots in {screens}")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
