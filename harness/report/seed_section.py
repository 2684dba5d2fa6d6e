"""The report's seed-paper sections, from a results folder's data only (no sweep code).

* the model x envmap grid (the seed's Fig. 7/8) at degree 3 (the seed's) and 8: HDR tiles that
  flip between SH and GT on click, re-exposed live by one exposure slider;
* the rotating environment: error vs angle and the animated turntable (Fig. 1);
* the MC sample directions over each envmap (Fig. 6);
* the reconstructed light L'(s) beside each map, negative lobes marked, with its exact
  Parseval error.

What it reads: ``results.json`` -> ``figures`` (file names written by the sweep),
``results.csv`` rows, ``rotations.csv`` and the image files those name. HDR tiles are embedded
once each (:func:`hdr_store`) as RGBE pixels (mantissas | exponents side by side, opaque, so no
alpha premultiplication touches them) in lossless WebP, and tone-mapped in the page by
:data:`SCRIPT` (a canvas may read back inline images only); the turntables and envmap figures are
linked from ``images/`` beside the page. Nothing is fetched from outside the folder.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path

import numpy as np

GRID_DEGREES = (3, 8)  # the seed's degree and the sweep's usual top

STYLE = """
.hdrgrid{border-collapse:collapse}.hdrgrid td{padding:3px;text-align:center;vertical-align:top;border:1px solid #ddd}
canvas.hdr{cursor:pointer;width:160px;height:auto;image-rendering:pixelated;display:block;margin:auto}
.tilelabel{font-size:.75em;color:#444}.exposure{position:sticky;top:0;background:#fff;padding:6px 0;z-index:2;
border-bottom:1px solid #eee}.exposure input{vertical-align:middle;width:240px}
img.fig{max-width:100%}
"""

SCRIPT = r"""
(function () {
  'use strict';
  var cache = {};
  var stops = 0;
  function decode(src, done) {
    if (cache[src]) { done(cache[src]); return; }
    var im = new Image();
    im.onload = function () {
      var w = im.width / 2, h = im.height, c = document.createElement('canvas');
      c.width = im.width; c.height = h;
      var g = c.getContext('2d');
      g.drawImage(im, 0, 0);
      var d = g.getImageData(0, 0, im.width, h).data, f = new Float32Array(w * h * 3), m = new Uint8Array(w * h);
      for (var y = 0; y < h; y++) {
        for (var x = 0; x < w; x++) {
          var i = 4 * (y * 2 * w + x), e = d[4 * (y * 2 * w + w + x)], k = y * w + x;
          if (e === 0) { continue; }
          var s = Math.pow(2, e - 136);
          f[3 * k] = (d[i] + 0.5) * s; f[3 * k + 1] = (d[i + 1] + 0.5) * s; f[3 * k + 2] = (d[i + 2] + 0.5) * s;
          m[k] = 1;
        }
      }
      cache[src] = {w: w, h: h, f: f, m: m};
      done(cache[src]);
    };
    im.src = (window.SHBENCH_HDR || {})[src] || src;  // a key of the page's one copy of each tile, or a URI
  }
  function srgb(x) { return x <= 0.0031308 ? 12.92 * x : 1.055 * Math.pow(x, 1 / 2.4) - 0.055; }
  function draw(cv) {
    var which = cv.getAttribute('data-show') || 'a';
    decode(cv.getAttribute('data-' + which), function (img) {
      cv.width = img.w; cv.height = img.h;
      var g = cv.getContext('2d'), out = g.createImageData(img.w, img.h), o = out.data;
      var k = parseFloat(cv.getAttribute('data-exposure')) * Math.pow(2, stops);
      for (var p = 0; p < img.w * img.h; p++) {
        for (var c = 0; c < 3; c++) {
          var v = img.f[3 * p + c] * k;
          v = v / (1 + v);
          o[4 * p + c] = Math.round(255 * Math.min(1, Math.max(0, srgb(v))));
        }
        o[4 * p + 3] = 255;
      }
      g.putImageData(out, 0, 0);
      var root = document.documentElement;  // how many tile draws finished (read by the Chromium test)
      root.setAttribute('data-hdr-drawn', String(parseInt(root.getAttribute('data-hdr-drawn') || '0', 10) + 1));
      var label = document.getElementById(cv.id + '-label');
      if (label) { label.textContent = cv.getAttribute('data-label-' + which); }
    });
  }
  function all() { var t = document.querySelectorAll('canvas.hdr'); for (var i = 0; i < t.length; i++) { draw(t[i]); } }
  document.addEventListener('click', function (ev) {
    var cv = ev.target;
    if (!cv.classList || !cv.classList.contains('hdr')) { return; }
    cv.setAttribute('data-show', cv.getAttribute('data-show') === 'b' ? 'a' : 'b');
    draw(cv);
  });
  document.addEventListener('input', function (ev) {
    if (!ev.target.classList || !ev.target.classList.contains('exposure-slider')) { return; }
    stops = parseFloat(ev.target.value);
    var s = document.querySelectorAll('.exposure-value');
    for (var i = 0; i < s.length; i++) { s[i].textContent = (stops >= 0 ? '+' : '') + stops.toFixed(1) + ' EV'; }
    all();
  });
  if (document.readyState === 'loading') { document.addEventListener('DOMContentLoaded', all); } else { all(); }
})();
"""


def _uri(data: bytes, mime: str) -> str:
    return f"data:{mime};base64," + base64.b64encode(data).decode("ascii")


def _mime(name: str) -> str:
    return "image/jpeg" if name.lower().endswith((".jpg", ".jpeg")) else "image/png"


def _file_img(path: Path, alt: str) -> str:
    """A lazily loaded link to a file of the sweep's ``images/`` (beside the page): never embedded."""
    from .page import linked_img

    return linked_img(path.parent, path.name, alt)


def _figure(inner: str, caption: str) -> str:
    if not inner:
        return ""
    return f"<figure>{inner}<figcaption>{html.escape(caption)}</figcaption></figure>"


def rgbe_png(image, mask=None) -> bytes:
    """An opaque PNG (H, 2W) of a linear HDR image: RGB mantissas left, the shared exponent right.

    Radiance's RGBE: for a pixel with max channel v > 0, E = frexp(v)[1] + 128 and each channel
    is floor(x 256 / 2^(E - 128)); decoding (x = (m + 1/2) 2^(E - 136)) has a relative error
    below 2^-8. Negative channels (SH ringing) are clamped to 0; pixels outside ``mask`` (or
    with all channels <= 0) get E = 0, i.e. no value.
    """
    from .images import png_bytes

    x = np.maximum(np.nan_to_num(np.asarray(image, np.float64)[..., :3], nan=0.0, posinf=0.0), 0.0)
    v = x.max(axis=-1)
    valid = v > 1e-30
    if mask is not None:
        valid &= np.asarray(mask, bool)
    _, e = np.frexp(np.where(valid, v, 1.0))
    e = np.clip(e, -127, 127)
    scale = np.ldexp(256.0, -e)[..., None]
    mant = np.clip(np.floor(x * scale), 0, 255).astype(np.uint8)
    exp = np.where(valid, e + 128, 0).astype(np.uint8)
    mant[~valid] = 0
    h, w = v.shape
    out = np.zeros((h, 2 * w, 3), np.uint8)
    out[:, :w] = mant
    out[:, w:] = exp[..., None]
    return png_bytes(out)


def rgbe_webp(image, mask=None) -> bytes:
    """:func:`rgbe_png`'s pixels as a lossless WebP: the same bytes decoded, measured 43 % smaller on the
    default sweep's tiles (the page embeds one per model x envmap x degree)."""
    import io

    from PIL import Image

    with Image.open(io.BytesIO(rgbe_png(image, mask))) as im:
        buf = io.BytesIO()
        im.convert("RGB").save(buf, format="WEBP", lossless=True, method=4)
    return buf.getvalue()


def decode_rgbe_png(data: bytes) -> np.ndarray:
    """Inverse of :func:`rgbe_png` and :func:`rgbe_webp` (for tests): (H, W, 3) float64, 0 where no value."""
    import io

    from PIL import Image

    with Image.open(io.BytesIO(data)) as im:
        a = np.asarray(im.convert("RGB"), np.float64)
    w = a.shape[1] // 2
    e = a[:, w:, 0]
    out = (a[:, :w] + 0.5) * np.ldexp(1.0, (e - 136).astype(int))[..., None]
    out[e == 0] = 0.0
    return out


def _read_exr(path: Path):
    import OpenEXR

    with OpenEXR.File(str(path)) as f:
        channels = {name: ch.pixels for name, ch in f.channels().items()}
    for key in ("RGB", "RGBA"):
        if key in channels:
            return np.asarray(channels[key], dtype=np.float32)[..., :3]
    return np.stack([np.asarray(channels[c], dtype=np.float32) for c in "RGB"], axis=-1)


def hdr_tile(tile_id: str, a_key: str, b_key: str, label_a: str, label_b: str, exposure: float) -> str:
    """A canvas showing HDR image a (click: b), tone-mapped in the page at ``exposure`` x the slider.

    ``a_key``, ``b_key``: keys of :func:`hdr_store` (each image embedded once however many tiles show it)
    or ``data:`` URIs. The images stay inline: a canvas may not read back pixels of a ``file:`` image.
    """
    return (f'<canvas class="hdr" id="{tile_id}" data-show="a" data-a="{html.escape(a_key)}" '
            f'data-b="{html.escape(b_key)}" data-label-a="{html.escape(label_a)}" '
            f'data-label-b="{html.escape(label_b)}" data-exposure="{exposure:.6g}" '
            f'title="click: {html.escape(label_a)} / {html.escape(label_b)}"></canvas>'
            f'<div class="tilelabel" id="{tile_id}-label">{html.escape(label_a)}</div>')


def _image_mime(data: bytes) -> str:
    return "image/webp" if data[:4] == b"RIFF" and data[8:12] == b"WEBP" else "image/png"


def hdr_store(images: dict) -> str:
    """The page's one copy of each HDR tile: ``<script>`` adding {key: data URI} to ``window.SHBENCH_HDR``
    (merged: several sections may each store their tiles)."""
    import json

    return ("<script>window.SHBENCH_HDR = Object.assign(window.SHBENCH_HDR || {}, "
            + json.dumps({k: _uri(v, _image_mime(v)) for k, v in images.items()}) + ");</script>")


EXPOSURE_SLIDER = ('<div class="exposure">Exposure of the HDR tiles: <input type="range" class="exposure-slider" '
                   'min="-6" max="6" step="0.5" value="0" aria-label="exposure in stops"> '
                   '<span class="exposure-value">+0.0 EV</span> &middot; click a tile to flip SH / GT</div>')


def _error_of(rows, scene, envmap, degree):
    for r in rows:
        if (r["scene"], r["envmap"], r["degree"], r["method"], r["window"], r.get("transport", "unshadowed")) == (
                scene, envmap, degree, "quadrature", "none", "unshadowed"):
            return r
    return None


def _pct(value) -> str:
    """A relative error as every table shows it (:func:`harness.metrics.format_error`: never ``0.00 %``)."""
    from ..metrics import format_error

    return format_error(value)


def grid_section(folder: Path, figures: dict, rows: list) -> str:
    """Models x envmaps at degree 3 and 8: flip tiles (SH, click: GT) and the error of each."""
    grid = figures.get("grid") or {}
    cells = grid.get("cells") or {}
    if not cells:
        return ""
    images = folder / "images"
    scenes = grid.get("scenes") or sorted(cells)
    envmaps = grid.get("envmaps") or sorted({e for s in cells.values() for e in s})
    parts = ["<h2>The seed's table: models × envmaps</h2>",
             "<p>As in the seed paper's Fig. 7/8: every model under every envmap, SH irradiance shading from "
             "the exact projection (no window) against the Mitsuba ground truth. Each tile shows the SH image; "
             "click it for the GT (and back). The slider re-exposes every HDR tile (Reinhard, sRGB). The number "
             "is the noise-debiased relative RMS error (upper bound when not resolved).</p>", EXPOSURE_SLIDER]
    decoded, exposures, used = {}, {}, set()

    def png(name):
        if name not in decoded:
            path = images / name
            image = _read_exr(path) if path.is_file() else None
            decoded[name] = None if image is None else rgbe_webp(image)
            if image is not None:  # the sweep's exposure: 1 / mean luminance of the covered (non-zero) pixels
                from ..conventions import rec709_luminance

                lum = rec709_luminance(np.asarray(image, np.float64))
                covered = lum[np.asarray(image).max(axis=-1) > 0]
                exposures[name] = 1.0 / float(covered.mean()) if covered.size and covered.mean() > 0 else 1.0
        return decoded[name]

    for degree in grid.get("degrees", []):
        table = ["<table class='hdrgrid'><tr><th></th>" + "".join(f"<th>{html.escape(s)}</th>" for s in scenes) + "</tr>"]
        for env in envmaps:
            line = [f"<tr><th class='l'>{html.escape(env)}</th>"]
            for scene in scenes:
                cell = cells.get(scene, {}).get(env)
                sh_name = (cell or {}).get("sh", {}).get(str(degree))
                gt_png = png(cell["gt"]) if cell and cell.get("gt") else None
                sh_png = png(sh_name) if sh_name else None
                if gt_png is None or sh_png is None:
                    line.append("<td>–</td>")
                    continue
                r = _error_of(rows, scene, env, degree)
                err = "–" if r is None else (_pct(r.get("rel_rmse_debiased")) if r.get("resolved", True)
                                             else "< " + _pct(r.get("rel_rmse_upper")))
                tile = hdr_tile(f"t-{degree}-{scene}-{env}".replace("/", "_").replace(":", "_"), sh_name, cell["gt"],
                                f"SH L{degree}: {err}", "GT (Mitsuba)", exposures.get(cell["gt"], 1.0))
                used.update((sh_name, cell["gt"]))
                line.append(f"<td>{tile}</td>")
            table.append("".join(line) + "</tr>")
        table.append("</table>")
        parts.append(f"<h3>Degree {degree}</h3>" + "".join(table))
    parts.insert(2, hdr_store({name: decoded[name] for name in decoded if name in used}))
    return "\n".join(parts)


def read_rotations_csv(path) -> list[dict]:
    """Rows of a sweep's ``rotations.csv`` ([] when absent): text columns kept, numbers parsed."""
    import csv

    path = Path(path)
    if not path.is_file():
        return []
    text = {"scene", "envmap", "axis"}
    rows = []
    with open(path, newline="", encoding="utf-8") as f:
        for raw in csv.DictReader(f):
            row = {}
            for key, value in raw.items():
                if value == "":
                    row[key] = None
                elif key in text:
                    row[key] = value
                elif value in ("True", "False"):
                    row[key] = value == "True"
                else:
                    row[key] = int(value) if key == "degree" else float(value)
            rows.append(row)
    return rows


def rotation_section(folder: Path, figures: dict) -> str:
    """Error vs environment angle (SH rotation vs Mitsuba) and the turntables."""
    from .seed_figures import error_vs_angle_plot

    info = figures.get("rotations") or {}
    if not info:
        return ""
    rows = read_rotations_csv(folder / info.get("csv", "rotations.csv"))
    axis = " ".join(f"{x:g}" for x in info.get("axis", []))
    parts = ["<h2>Rotating environment</h2>",
             f"<p>The environment turned about ({html.escape(axis)}) by each angle: Mitsuba renders the map with "
             "its <code>to_world</code> rotated; SH rotates the unrotated map's coefficients "
             "(<code>rotate_coefficients</code>, no re-projection). Where SH rotation is right, the error moves "
             "with the angle only as much as the truncation (and, on non-convex models, the missing shadows) of "
             "that orientation of the light does; at high degree on convex models the curve is flat, at what the "
             "image comparison itself leaves (the GT noise floor, and on textured models the G-buffer's sampling "
             "of albedo edges against the box-filtered GT).</p>"]
    png = error_vs_angle_plot(rows)
    if png:
        parts.append(_figure(f'<img class="fig" src="{_uri(png, "image/png")}" alt="error vs angle">',
                             "Error vs rotation angle per scene, envmap and degree; dotted: GT noise floor."))
    spread = info.get("spread") or []
    if spread:
        head = ("scene", "envmap", "degree", "angles", "min", "mean", "max", "GT noise (mean)", "unresolved",
                "max |rot - reproj|")
        body = "".join("<tr>" + "".join(f"<td>{html.escape(str(v))}</td>" for v in (
            s["scene"], s["envmap"], s["degree"], s["angles"], _pct(s["min"]), _pct(s["mean"]), _pct(s["max"]),
            _pct(s["noise_mean"]), s.get("unresolved", "–"), f"{s['max_coeff_rotation_error']:.1e}")) + "</tr>"
            for s in spread)
        parts.append("<table><tr>" + "".join(f"<th>{h}</th>" for h in head) + "</tr>" + body + "</table>")
    for key, name in (info.get("turntables") or {}).items():
        parts.append(_figure(_file_img(folder / "images" / name, f"turntable {key}"),
                             f"{key}: turntable, GT | SH (degree {max(info.get('degrees', [0]))}) | error, "
                             f"one frame per angle ({', '.join(f'{a:g}°' for a in info.get('angles', []))})."))
    return "\n".join(parts)


def envmap_section(folder: Path, figures: dict) -> str:
    """Per envmap: the MC sample directions and the reconstructed light with its Parseval error."""
    envs = figures.get("envmaps") or {}
    if not envs:
        return ""
    images = folder / "images"
    parts = ["<h2>The envmaps: samples and the reconstructed light</h2>",
             "<p>Top: the sample directions each MC sampler draws (rows: "
             + html.escape(", ".join(next(iter(envs.values())).get("samplers", []))) +
             "; columns: N = 100 and 1000 on the equirect, then on the unfolded cube cross), the very points "
             "the projection of the first seed uses. Bottom: the reconstructed light L'(s) = Σ c Y(s) at each "
             "reported degree beside the map, at the map's exposure; blue marks negative lobes (deeper = more "
             "opaque); second row: the windows at the top degree. The table gives the exact relative L2 error "
             "of L' over the sphere (Parseval: ||L||² − 2 a·c + |a|², with ||L||² of Mitsuba's bilinear "
             "function) and the area of negative lobes.</p>"]
    for name, info in envs.items():
        body = []
        if info.get("samples"):
            body.append(_figure(_file_img(images / info["samples"], f"{name} samples"),
                                f"{name}: sample directions (seed {info.get('seed')})."))
        layout = " / ".join(" | ".join(x for x in row if x) for row in info.get("reconstruction_layout", []))
        body.append(_figure(_file_img(images / info["reconstruction"], f"{name} reconstruction"),
                            f"{name}: tiles {layout}."))
        entries = info.get("reconstructions") or []
        if entries:
            degrees = sorted({e["degree"] for e in entries})
            windows = list(dict.fromkeys(e["window"] for e in entries))
            by = {(e["window"], e["degree"]): e for e in entries}
            table = ["<table><tr><th class='l'>window</th>" + "".join(f"<th>L{d}</th>" for d in degrees) + "</tr>"]
            for w in windows:
                cells = []
                for d in degrees:
                    e = by.get((w, d))
                    neg = "" if e is None or e.get("negative_fraction") is None else \
                        f" ({100 * e['negative_fraction']:.0f} % neg.)"
                    cells.append(f"<td>{'' if e is None else _pct(e['radiance_rel_l2']) + neg}</td>")
                table.append(f"<tr><td class='l'>{html.escape(w)}</td>{''.join(cells)}</tr>")
            table.append("</table>")
            body.append("".join(table))
        parts.append(f"<details{' open' if name == next(iter(envs)) else ''}><summary>{html.escape(name)}</summary>"
                     + "".join(body) + "</details>")
    return "\n".join(parts)


def section(folder, doc: dict, rows: list) -> str:
    """Every seed section of a results folder ('' where the results hold none)."""
    folder = Path(folder)
    figures = doc.get("figures") or {}
    return "\n".join(x for x in (grid_section(folder, figures, rows), rotation_section(folder, figures),
                                 envmap_section(folder, figures)) if x)
