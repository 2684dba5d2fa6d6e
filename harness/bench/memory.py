"""Peak memory of one exact projection, measured in a fresh process.

The requirement (issue 6): projecting a 4096 x 2048 map at degree 16 must not
need more than 2 GB. A fresh interpreter is the honest place to measure it:
the bench's own process has already touched more memory (peak RSS never goes
down). The child builds the map in float32 (100 MB, as an Environment holds
it), records its RSS, projects, and reports both peaks.
"""

from __future__ import annotations

import json
import subprocess
import sys

LIMIT_BYTES = 2 * 1024**3


def _child(height: int, width: int, degree: int) -> dict:
    import resource

    import numpy as np

    from ..projection.quadrature import project_latlong

    def peak() -> int:
        return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024

    rng = np.random.default_rng(0)
    bitmap = rng.random((height, width, 3), dtype=np.float32)
    before = peak()
    project_latlong(bitmap, degree)
    return {"peak_rss_bytes": peak(), "peak_rss_before_projection_bytes": before,
            "map_bytes": int(bitmap.nbytes)}


def projection_memory(height: int = 2048, width: int = 4096, degree: int = 16, *,
                      limit_bytes: int = LIMIT_BYTES, timeout_s: float = 300.0) -> dict:
    """Peak RSS of a fresh process that builds an (H, W, 3) float32 map and projects it.

    Returns a dict with ``peak_rss_bytes`` (whole process: interpreter, numpy,
    the map, the projection), ``projection_bytes`` (the increase during the
    projection), ``limit_bytes`` and ``ok`` (peak within the limit).
    """
    code = ("import json, sys; from harness.bench.memory import _child; "
            f"print(json.dumps(_child({int(height)}, {int(width)}, {int(degree)})))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout_s)
    if done.returncode != 0:
        return {"height": height, "width": width, "degree": degree, "ok": False,
                "error": done.stderr.strip().splitlines()[-1] if done.stderr.strip() else f"exit {done.returncode}"}
    doc = json.loads(done.stdout.strip().splitlines()[-1])
    doc.update(height=height, width=width, degree=degree, limit_bytes=limit_bytes,
               projection_bytes=doc["peak_rss_bytes"] - doc["peak_rss_before_projection_bytes"],
               ok=doc["peak_rss_bytes"] <= limit_bytes)
    return doc
