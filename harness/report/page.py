"""Building blocks of the report page: inline figures, linked image tiles, tables.

The report's own figures (plots, drawn here) are embedded as ``data:`` URIs; the
sweep's images (``images/`` beside ``report.html``) are linked by relative URL
and loaded lazily, at the size they have on disk, so no byte is in the folder
twice. The page makes no request outside its folder (``tests/test_report_browser.py``).
"""

from __future__ import annotations

import base64
import html
from pathlib import Path

from .cells import format_cell


def _mime(data: bytes) -> str:
    return "image/webp" if data[:4] == b"RIFF" and data[8:12] == b"WEBP" else \
        "image/jpeg" if data[:2] == b"\xff\xd8" else "image/png"


def _data_uri(png: bytes) -> str:
    return f"data:{_mime(png)};base64," + base64.b64encode(png).decode("ascii")


def _img(png: bytes, alt: str, width: int | None = None) -> str:
    w = f' width="{width}"' if width else ""
    return f'<img src="{_data_uri(png)}" alt="{html.escape(alt)}"{w}>'


def _figure(png: bytes | None, caption: str) -> str:
    if png is None:
        return ""
    return f"<figure>{_img(png, caption)}<figcaption>{html.escape(caption)}</figcaption></figure>"


# the error heat maps' colour bar: drawn once, as the background of every legend (the page embeds nothing twice)
LEGEND = "<span class='legend' role='img' aria-label='error colour bar'></span>"


def legend_style() -> str:
    """CSS giving :data:`LEGEND` the colour bar of :func:`~harness.report.images.error_heatmap`."""
    from .images import colorbar_png

    return (".legend{display:inline-block;vertical-align:middle;width:256px;height:40px;background:"
            f"url({_data_uri(colorbar_png())}) no-repeat;background-size:contain}}")


IMAGES_URL = "images"  # the sweep's image folder (harness.sweep: IMAGES_DIR), beside report.html


def file_url(name: str) -> str:
    """Relative URL of a file of the sweep's image folder."""
    from urllib.parse import quote

    return f"{IMAGES_URL}/{quote(name)}"


def linked_img(images: Path, name: str | None, alt: str, css: str = "fig") -> str:
    """A lazily loaded ``<img>`` of ``images/name`` ('' when the file is missing)."""
    if not name or not (images / name).is_file():
        return ""
    return f'<img class="{css}" loading="lazy" src="{file_url(name)}" alt="{html.escape(alt)}">'


def _png_size(path: Path) -> tuple[int, int]:
    from PIL import Image

    with Image.open(path) as im:  # reads the header only
        return im.size


def tile(images: Path, name: str | None, alt: str) -> str:
    """One tile of an image grid: ``images/name`` linked, shown at its size (at least MIN_TILE px, nearest
    neighbour, as :func:`~harness.report.images.mosaic` enlarges small renders); '' when missing."""
    from .images import MIN_TILE

    if not name or not (images / name).is_file():
        return ""
    w, h = _png_size(images / name)
    f = max(1, -(-MIN_TILE // max(w, h, 1)))
    return (f'<img class="tile" loading="lazy" src="{file_url(name)}" width="{w * f}" height="{h * f}" '
            f'alt="{html.escape(alt)}">')


def tile_table(images: Path, rows, *, columns=None, row_labels=None) -> str | None:
    """A table of linked tiles: ``rows`` of file names (None: a gap); None when every file is missing.

    ``columns``: header labels (one per column); ``row_labels``: one per row, shown at its left.
    """
    cells = [[tile(images, name, name or "") if name else "" for name in row] for row in rows]
    if not any(c for row in cells for c in row):
        return None
    out = ["<table class='tiles'>"]
    if columns:
        out.append("<tr>" + ("<th></th>" if row_labels else "") +
                   "".join(f"<th>{html.escape(c)}</th>" for c in columns) + "</tr>")
    for i, row in enumerate(cells):
        label = f"<th class='l'>{html.escape(row_labels[i])}</th>" if row_labels else ""
        out.append("<tr>" + label + "".join(f"<td>{c}</td>" for c in row) + "</tr>")
    out.append("</table>")
    return "".join(out)


def _table(header, rows, left=2) -> str:
    out = ["<table><tr>" + "".join(f'<th class="{"l" if i < left else ""}">{html.escape(h)}</th>' for i, h in enumerate(header)) + "</tr>"]
    for r in rows:
        out.append("<tr>" + "".join(f'<td class="{"l" if i < left else ""}">{html.escape(format_cell(v))}</td>'
                                    for i, v in enumerate(r)) + "</tr>")
    out.append("</table>")
    return "\n".join(out)
