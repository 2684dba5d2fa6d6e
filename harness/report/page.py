"""Building blocks of the self-contained report page: inline PNGs, figures, tables.

Every image is embedded as a ``data:`` URI, so the page needs no other file
and makes no request (``tests/test_report_browser.py``).
"""

from __future__ import annotations

import base64
import html
from pathlib import Path

import numpy as np

from .images import mosaic
from .summary import format_cell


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


def _load_png(path: Path):
    from PIL import Image

    if not path.is_file():
        return None
    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


MOSAIC_WEBP_QUALITY = 90


def _mosaic_png(rows) -> bytes | None:
    """A grid of tiles (None = a gap) as one image, or None when every tile is missing.

    Encoded as lossy WebP at quality :data:`MOSAIC_WEBP_QUALITY`: these are 8-bit tone-mapped previews
    and error maps (the linear pixels are the EXR files beside them, the HDR tiles of the seed's grid),
    measured 2.8-3.6x smaller than PNG on the default sweep's grids; method 2: 2.4x faster to encode than
    method 4 for 3.5 % more bytes.
    """
    if all(t is None for r in rows for t in r):
        return None
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(mosaic(rows)).save(buf, format="WEBP", quality=MOSAIC_WEBP_QUALITY, method=2)
    return buf.getvalue()


def _table(header, rows, left=2) -> str:
    out = ["<table><tr>" + "".join(f'<th class="{"l" if i < left else ""}">{html.escape(h)}</th>' for i, h in enumerate(header)) + "</tr>"]
    for r in rows:
        out.append("<tr>" + "".join(f'<td class="{"l" if i < left else ""}">{html.escape(format_cell(v))}</td>'
                                    for i, v in enumerate(r)) + "</tr>")
    out.append("</table>")
    return "\n".join(out)
