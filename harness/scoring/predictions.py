"""Ground-truth HDRIs and the predictions matched to them.

Truths: EXR or Radiance HDR latlong maps, given as files or folders (a folder
gives its ``*.exr`` / ``*.hdr`` files, not recursively). Their file stems name
them and must be unique.

Predictions: every file under the predictions folder (recursively) whose
suffix is ``.exr`` / ``.hdr`` (an envmap prediction, any size) or a
coefficients file (``.json``, ``.txt``: our JSON as ``shbench project`` writes
it, or any engine format that ``shbench gate --convention`` reads,
:func:`harness.gate.external.read_coefficients_file`). A prediction belongs to
the truth whose stem is its own stem, or the longest truth stem it starts with
followed by one of ``-_.@+`` (``city.json``, ``city-yaw90.json``,
``methodA/city.exr`` all belong to ``city``). Its name is its path relative
to the predictions folder.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import UserError

ENVMAP_SUFFIXES = (".exr", ".hdr")
COEFFICIENT_SUFFIXES = (".json", ".txt")
SEPARATORS = "-_.@+"


@dataclass(frozen=True)
class Truth:
    """A ground-truth HDRI: its stem (the name predictions match) and path."""

    stem: str
    path: str


@dataclass(frozen=True)
class PredictionFile:
    """A prediction file: ``name`` (relative to the predictions folder), path, kind {"sh", "envmap"}, truth stem."""

    name: str
    path: str
    kind: str
    truth: str


def find_truths(items) -> list[Truth]:
    """The truths of ``--truth`` (files and folders), sorted by stem; bad input is a :class:`UserError`."""
    if isinstance(items, (str, Path)):
        items = [items]
    paths = []
    for item in items:
        p = Path(item)
        if p.is_dir():
            found = sorted(q for q in p.iterdir() if q.suffix.lower() in ENVMAP_SUFFIXES and q.is_file())
            if not found:
                raise UserError(f"--truth folder {p} holds no .exr or .hdr file")
            paths.extend(found)
        elif p.is_file():
            if p.suffix.lower() not in ENVMAP_SUFFIXES:
                raise UserError(f"--truth {p} is not an EXR or HDR file (a ground truth is a latlong HDRI)")
            paths.append(p)
        else:
            raise UserError(f"--truth {p} does not exist")
    truths = {}
    for p in paths:
        if p.stem in truths and Path(truths[p.stem].path).resolve() != p.resolve():
            raise UserError(f"two truths have the stem {p.stem!r} ({truths[p.stem].path}, {p}); rename one")
        truths[p.stem] = Truth(p.stem, str(p))
    return [truths[k] for k in sorted(truths)]


def match_truth(stem: str, truth_stems) -> str | None:
    """The truth stem a prediction stem belongs to (equal, or the longest prefix + separator), or None."""
    best = None
    for t in truth_stems:
        if stem == t:
            return t
        if stem.startswith(t) and len(stem) > len(t) and stem[len(t)] in SEPARATORS:
            if best is None or len(t) > len(best):
                best = t
    return best


def find_predictions(folder, truths: list[Truth]) -> tuple[list[PredictionFile], list[str]]:
    """(matched predictions sorted by name, names of prediction files matching no truth)."""
    root = Path(folder)
    if not root.is_dir():
        if root.is_file():
            raise UserError(f"--predictions {root} is a file; give the folder that holds the predictions")
        raise UserError(f"--predictions folder {root} does not exist")
    stems = [t.stem for t in truths]
    matched, unmatched = [], []
    for p in sorted(root.rglob("*")):
        if not p.is_file() or p.name.startswith("."):
            continue
        suffix = p.suffix.lower()
        if suffix in ENVMAP_SUFFIXES:
            kind = "envmap"
        elif suffix in COEFFICIENT_SUFFIXES:
            kind = "sh"
        else:
            continue
        name = p.relative_to(root).as_posix()
        truth = match_truth(p.stem, stems)
        if truth is None:
            unmatched.append(name)
        else:
            matched.append(PredictionFile(name, str(p), kind, truth))
    if not matched:
        raise UserError(f"no prediction in {root} matches a truth by file stem (truths: "
                        f"{', '.join(stems[:8])}{', ...' if len(stems) > 8 else ''}); name them e.g. "
                        f"{stems[0]}.json or {stems[0]}-method.exr")
    return matched, unmatched


@dataclass(frozen=True)
class SHPrediction:
    """Coefficients read from a file and converted to our convention (radiance SH, (K, 3) float64)."""

    values: np.ndarray
    convention: str
    variant: str

    @property
    def degree(self) -> int:
        from ..conventions import degree_of

        return degree_of(self.values.shape[0])


def load_sh(path, convention: str | None = None) -> SHPrediction:
    """Read a coefficients file and convert it to our radiance SH (:mod:`harness.gate.external`)."""
    from ..gate.external import read_coefficients_file, to_ours

    raw, used, variant, _ = read_coefficients_file(path, convention)
    values = np.asarray(to_ours(raw, used, variant), dtype=np.float64)
    if not np.all(np.isfinite(values)):
        raise UserError(f"{path}: coefficients contain NaN or infinite values")
    return SHPrediction(values, used, variant or "")


def load_envmap(path):
    """An envmap prediction as an Environment (small negative lossy-compression noise zeroed, as for truths)."""
    from ..envmap.io import load_latlong

    return load_latlong(path, name=Path(path).stem)


def map_size(path) -> tuple[int, int] | None:
    """(width, height) of a latlong EXR or Radiance HDR from its header, without decoding it (None: unreadable)."""
    p = Path(path)
    try:
        if p.suffix.lower() == ".exr":
            import OpenEXR

            with OpenEXR.File(str(p), header_only=True) as f:
                low, high = f.header()["dataWindow"]
            return int(high[0] - low[0] + 1), int(high[1] - low[1] + 1)
        with open(p, "rb") as f:  # Radiance: text header, a blank line, then "-Y H +X W"
            for _ in range(64):
                line = f.readline(4096)
                if not line:
                    return None
                parts = line.split()
                if len(parts) == 4 and parts[0] in (b"-Y", b"+Y") and parts[2] in (b"+X", b"-X"):
                    return int(parts[3]), int(parts[1])
    except Exception:  # a broken file is reported when it is loaded
        return None
    return None
