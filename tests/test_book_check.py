"""The built book's browser checks (rse.book_check): each check finds its defect on a
small hand-made measure, and a page rendered in Chromium is measured as it shows (the
last test, skipped where Chromium or Playwright is missing)."""

from __future__ import annotations

import io

import pytest
from PIL import Image, PngImagePlugin

from rse import book_check as bc
from rse.book import MACHINE_PATHS


def _measure(**kw) -> bc.Measure:
    """A measure of ``intro.html`` at the phone viewport with nothing wrong but ``kw``."""
    base = dict(page="intro.html", width=390, height=844, scroll_width=390)
    return bc.Measure(**{**base, **kw})


def test_the_tally_below_the_first_screen_is_a_defect():
    ok = _measure(width=1400, height=900, tally_bottom=420, badge_bottom=400)
    assert bc.tally_defects(ok) == []
    low = _measure(width=1400, height=900, tally_bottom=1020, badge_bottom=950)
    found = bc.tally_defects(low)
    assert len(found) == 2 and all(line.startswith("intro.html @1400x900: ") for line in found)
    assert "tally ends at 1020 px" in found[0] and "badge ends at 950 px" in found[1]
    assert bc.tally_defects(_measure(width=1400, height=900)) == [
        "intro.html @1400x900: no verdict badge (the scoreboard's tally) on the page"
    ]
    # only the intro's first screen at the desktop viewport is checked
    assert bc.tally_defects(_measure(tally_bottom=2000, badge_bottom=2000)) == []
    other = _measure(page="api.html", width=1400, height=900)
    assert bc.tally_defects(other) == []


def test_a_page_wider_than_the_phone_is_a_defect():
    assert bc.width_defects(_measure(scroll_width=391)) == []  # a pixel of rounding
    wide = _measure(scroll_width=612, overflowing=("table.table (right edge 612 px)",))
    assert bc.width_defects(wide) == [
        "intro.html @390x844: the page is 612 px wide, wider than the 390 px screen: "
        "sticks out: table.table (right edge 612 px)"
    ]
    assert bc.width_defects(_measure(width=1400, height=900, scroll_width=1600)) == []


def test_a_verdict_off_the_phone_screen_outside_a_scroll_box_is_a_defect():
    on_screen = bc.VerdictCell("GM beats NS", left=300, right=380)
    scrolled = bc.VerdictCell("GM beats BC", left=500, right=600, box_left=10, box_right=380)
    box_too_wide = bc.VerdictCell("NS beats BC", left=500, right=600, box_left=0, box_right=700)
    off = bc.VerdictCell("LSTM beats FM", left=500, right=600)
    m = _measure(verdict_cells=(on_screen, scrolled, box_too_wide, off))
    found = bc.verdict_cell_defects(m)
    assert [line.split("'")[1] for line in found] == ["NS beats BC", "LSTM beats FM"]
    assert found[1] == (
        "intro.html @390x844: the verdict of row 'LSTM beats FM' lies off the screen "
        "(500-600 px) and its table does not scroll in a box of its own"
    )
    assert bc.verdict_cell_defects(_measure(width=1400, height=900, verdict_cells=(off,))) == []


def test_a_shrunk_image_or_its_too_small_text_is_a_defect():
    fine = bc.ImageMeasure("file:///b/_images/a.png", natural_width=800, width=700)
    shrunk = bc.ImageMeasure("file:///b/_images/b.png", natural_width=1200, width=360)
    svg = bc.ImageMeasure("file:///b/_static/logo.svg", natural_width=1200, width=100)
    small_text = bc.ImageMeasure(
        "file:///b/_images/c.png", natural_width=1000, width=700, min_font_pt=6, dpi=100
    )
    broken = bc.ImageMeasure("file:///b/_images/d.png", natural_width=0, width=24)
    found = bc.image_defects(_measure(images=(fine, shrunk, svg, small_text, broken)))
    assert found == [
        "intro.html @390x844: image b.png is shown at 30% of its natural width "
        "(360 of 1200 px; at least 60%)",
        "intro.html @390x844: image c.png's smallest text (6 pt at 100 dpi) is 5.8 px on "
        "screen (at least 8 px)",
        "intro.html @390x844: image d.png does not load",
    ]
    # without a font record the text is not judged
    unrecorded = bc.ImageMeasure("file:///b/_images/c.png", natural_width=1000, width=700)
    assert bc.image_defects(_measure(images=(unrecorded,))) == []


def test_a_machine_path_in_the_visible_text_is_a_defect():
    assert bc.machine_path_defects(_measure(text="see data/results/mover")) == []
    found = bc.machine_path_defects(_measure(text="wrote /scratch/someone/rse/x.json here"))
    assert found == ["intro.html @390x844: shows the machine's path /scratch/someone/rse/x.json"]
    here = bc.machine_path_defects(_measure(text=f"from {MACHINE_PATHS[0]}/data"))
    assert here[0] == f"intro.html @390x844: shows the machine's path {MACHINE_PATHS[0]}"


def test_defects_runs_every_check():
    m = _measure(scroll_width=500, text="/home/x/y")
    assert [line.split(": ")[1][:8] for line in bc.defects([m])] == ["the page", "shows th"]


def test_the_font_record_is_read_from_the_png_text_chunks():
    def png(**chunks) -> bytes:
        info = PngImagePlugin.PngInfo()
        for key, value in chunks.items():
            info.add_text(key, value)
        out = io.BytesIO()
        Image.new("RGB", (4, 4)).save(out, format="png", pnginfo=info, dpi=(120, 120))
        return out.getvalue()

    assert bc.png_font_record(png(min_font_pt="7.5", dpi="150")) == (7.5, 150.0)
    font, dpi = bc.png_font_record(png(Description="a caption"))
    assert font is None and dpi == pytest.approx(120, abs=0.1)  # the pHYs chunk
    assert bc.png_font_record(b"not a png") == (None, None)


def test_pages_skips_indices_assets_and_redirects(tmp_path):
    for name in ["intro.html", "search.html", "genindex.html", "_static/x.html", "a/b.html"]:
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text("<html></html>")
    (tmp_path / "index.html").write_text('<meta http-equiv="Refresh" content="0; url=intro.html">')
    assert [p.relative_to(tmp_path).as_posix() for p in bc.pages(tmp_path)] == [
        "a/b.html",
        "intro.html",
    ]
    assert bc.screen_name("a/b.html", 390) == "a__b-390.png"


@pytest.mark.skipif(bool(bc.browser_missing()), reason=bc.browser_missing() or "")
def test_chromium_finds_a_too_wide_element(tmp_path):
    """A real page in headless Chromium: a wide block and a long word make the page
    wider than the phone, and a wide table inside its own scroll box does not."""
    from playwright.sync_api import sync_playwright

    page_file = tmp_path / "wide.html"
    page_file.write_text(
        '<html><head><meta name="viewport" content="width=device-width"></head><body>'
        '<div style="overflow-x:auto"><table><tr><td>claim</td>'
        '<td style="padding-left:700px"><span class="verdict">✓ reproduced</span></td>'
        '</tr></table></div><pre class="wide" style="width:600px">x</pre>'
        f"<h2>{'w' * 80}</h2></body></html>"
    )
    with sync_playwright() as p:
        browser = bc.launch(p)
        try:
            page = browser.new_page(viewport={"width": 390, "height": 844})
            page.goto(page_file.as_uri())
            m = bc.measure(page, "wide.html", 390, 844)
        finally:
            browser.close()
    assert m.scroll_width > 600
    found = bc.width_defects(m)
    assert len(found) == 1 and 'pre.wide "x" (right edge' in found[0]
    assert 'h2 "www' in found[0]  # a word that runs out of its heading's box
    assert len(m.verdict_cells) == 1 and m.verdict_cells[0].right > 390
    assert bc.verdict_cell_defects(m) == []  # its box scrolls and fits the screen
    assert m.badge_bottom is not None and m.badge_bottom < 844
