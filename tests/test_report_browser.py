"""The report page in headless Chromium: loads offline with no console error and no external request;
the first screen holds the findings and the two mission figures; every linked image of the sweep's
``images/`` loads (lazily, once its section opens); HDR tiles draw, flip SH/GT on click and follow the
exposure slider; figures are >= 128 px."""

from __future__ import annotations

import os
import re

import pytest

from chromium_cdp import Page, chromium_binary

if chromium_binary() is None:
    if os.environ.get("CI") == "true":
        raise RuntimeError("CI=true but no chromium on PATH: install Debian's chromium (run.sh does as root)")
    pytest.skip("no chromium on PATH (apt-get install -y chromium); the report's browser test needs it",
                allow_module_level=True)

DRAWN = ("parseInt(document.documentElement.getAttribute('data-hdr-drawn') || '0') >= "
         "document.querySelectorAll('canvas.hdr').length")
PIXEL_SUM = ("(function(c){var d=c.getContext('2d').getImageData(0,0,c.width,c.height).data,s=0;"
             "for(var i=0;i<d.length;i+=4){s+=d[i]+d[i+1]+d[i+2];}return s;})(document.querySelector('canvas.hdr'))")


@pytest.fixture(scope="module")
def report(tmp_path_factory, variant):
    from harness.sweep import GroundTruthConfig, SweepConfig, run_sweep

    out = tmp_path_factory.mktemp("browser-report")
    config = SweepConfig(name="browser", envmaps=("synthetic:gradient-sky",), scenes=("sphere", "suzanne"),
                         degrees=(0, 1, 3), samplers=("uniform",), samples=(100, 1000), seeds=(0,),
                         windows=("none", "hann"), image_degrees=(1, 3),
                         ground_truth=GroundTruthConfig(spp=16, resolution=16, subpixel=1),
                         rotation_angles=(0.0, 120.0, 240.0), rotation_scenes=("sphere",),
                         rotation_envmaps=("synthetic:gradient-sky",), rotation_degrees=(3,))
    run_sweep(config, out, progress=False)
    return out / "report.html"


def test_page_is_self_contained(report):
    text = report.read_text()
    assert not re.search(r"""(?:src|href|url)\s*[=(]\s*["']?\s*(?:https?:)?//""", text, re.I)
    for section in ("The seed's table", "Rotating environment", "The envmaps: samples"):
        assert section in text


def test_page_loads_without_errors_or_requests_and_tiles_work(report):
    with Page() as page:
        page.open(report)
        page.wait_for(DRAWN)
        assert page.evaluate("document.querySelectorAll('canvas.hdr').length") == 2  # 2 scenes x 1 map x degree 3
        # the first screen (1400 x 1000): the findings paragraph and the two mission figures, before any section
        first = page.evaluate("[document.querySelector('.findings').getBoundingClientRect().top, "
                              "...[...document.querySelectorAll('.mission img')].map(i => i.getBoundingClientRect().bottom), "
                              "document.querySelector('details.section').getBoundingClientRect().top]")
        findings_top, *bottoms, section_top = first
        assert len(bottoms) == 2 and findings_top < max(bottoms) <= 1000 and section_top > max(bottoms), first
        # the sections start closed but one, so their linked images wait; opened, every image loads
        assert page.evaluate("[...document.querySelectorAll('details.section')].filter(d => !d.open).length") >= 3
        page.evaluate("document.querySelectorAll('details').forEach(d => { d.open = true; });"
                      "document.querySelectorAll('img').forEach(i => { i.loading = 'eager'; })")
        page.wait_for("[...document.images].every(i => i.complete)")
        # every figure image decoded, and at least 128 px on its short side (the colour-bar legend excepted):
        # the page's own figures as drawn, the sweep's tiles as shown (16 px renders enlarged like a mosaic's)
        sizes = page.evaluate("[...document.images].filter(i => !/colour bar/.test(i.alt))"
                              ".map(i => [i.complete && i.naturalWidth > 0, i.classList.contains('tile') ? "
                              "Math.min(i.width, i.height) : Math.min(i.naturalWidth, i.naturalHeight), i.alt])")
        assert sizes and all(ok for ok, _, _ in sizes), [s for s in sizes if not s[0]]
        assert all(short >= 128 for _, short, _ in sizes), [s for s in sizes if s[1] < 128]
        linked = page.evaluate("[...document.images].map(i => i.src).filter(u => !u.startsWith('data:'))")
        images_url = (report.parent / "images").resolve().as_uri() + "/"
        assert linked and all(u.startswith(images_url) for u in linked), linked[:5]
        # click flips SH -> GT -> SH: other pixels, other label
        sh = page.evaluate(PIXEL_SUM)
        label = page.evaluate("document.querySelector('.tilelabel').textContent")
        page.evaluate("document.querySelector('canvas.hdr').click()")
        page.wait_for("document.querySelector('canvas.hdr').getAttribute('data-show') === 'b'")
        page.wait_for(f"{PIXEL_SUM} !== {sh}")
        assert page.evaluate("document.querySelector('.tilelabel').textContent") == "GT (Mitsuba)" != label
        page.evaluate("document.querySelector('canvas.hdr').click()")
        page.wait_for(f"{PIXEL_SUM} === {sh}")
        # the exposure slider: +3 EV brightens every tile, -3 EV darkens it
        page.evaluate("(function(s){s.value='3';s.dispatchEvent(new Event('input',{bubbles:true}));})"
                      "(document.querySelector('.exposure-slider'))")
        page.wait_for(f"{PIXEL_SUM} > {sh}")
        assert page.evaluate("document.querySelector('.exposure-value').textContent") == "+3.0 EV"
        page.evaluate("(function(s){s.value='-3';s.dispatchEvent(new Event('input',{bubbles:true}));})"
                      "(document.querySelector('.exposure-slider'))")
        page.wait_for(f"{PIXEL_SUM} < {sh}")
        # the turntable is an animated PNG the browser decoded
        assert page.evaluate("[...document.images].some(i => /turntable/.test(i.alt) && i.naturalWidth > 0)")
        errors, urls = page.console_errors(), page.requested_urls()
    assert errors == []
    external = [u for u in urls if not u.startswith(("file://", "data:"))]
    assert external == [], external
    assert urls[0] == report.resolve().as_uri()
