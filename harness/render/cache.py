"""Content-addressed on-disk store of arrays: ground-truth renders, PRT transfer matrices.

A cached result is one ``.npz`` file ``<dir>/<key[:2]>/<key>.npz`` holding its
arrays and a JSON header (the inputs the key was computed from, timings, a
SHA-256 of the array bytes). The key is the SHA-256 of the JSON of every
input that changes the result (:func:`cache_key`), so a changed input is a
new file, never a stale hit. Writes are atomic (temporary file, fsync,
rename): a crash leaves the old file or the new one. Reads verify the
header's key, format and checksum; a missing, truncated or corrupt file reads
as a miss (with a warning for damage), and the caller recomputes it.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import warnings
from pathlib import Path

import numpy as np

from ..errors import UserError


def cache_key(inputs: dict) -> str:
    """SHA-256 (hex) of the canonical JSON of ``inputs``."""
    return hashlib.sha256(json.dumps(inputs, sort_keys=True).encode()).hexdigest()


def source_hash(*modules) -> str:
    """SHA-256 of the source files of ``modules``: any code change is a new cache key."""
    h = hashlib.sha256()
    for module in modules:
        h.update(Path(module.__file__).read_bytes())
    return h.hexdigest()


def array_checksum(arrays: dict) -> str:
    """SHA-256 over the shape and bytes of every array, in name order.

    For a single array this is ``sha256(str(shape) + bytes)``, the checksum
    ground-truth files of format 1 were written with.
    """
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


class ArrayCache:
    """A folder of content-addressed ``.npz`` results.

    Parameters
    ----------
    directory : path
        Root folder (created on the first store).
    label : str
        What is stored, for messages ("ground-truth", "transfer").
    format : int
        Layout version written into every header; files of another version
        read as misses.
    dtypes : dict, optional
        ``{array name: dtype}`` the arrays are converted to when read.
    """

    def __init__(self, directory, *, label: str, format: int, dtypes: dict | None = None):
        self.directory = Path(directory)
        self.label = label
        self.format = int(format)
        self.dtypes = dict(dtypes or {})

    def path(self, key: str) -> Path:
        return self.directory / key[:2] / f"{key}.npz"

    def load_arrays(self, key: str, names) -> tuple[dict, dict] | None:
        """({name: array}, header) of ``key``, or None when absent or damaged (damage warns)."""
        path = self.path(key)
        if not path.exists():
            return None
        try:
            with np.load(path, allow_pickle=False) as data:
                header = json.loads(bytes(data["header"]).decode())
                arrays = {name: np.array(data[name], dtype=self.dtypes.get(name)) for name in names}
            if header.get("key") != key or header.get("format") != self.format:
                raise ValueError("header does not match the key")
            if array_checksum(arrays) != header.get("checksum"):
                raise ValueError("checksum mismatch")
        except Exception as error:  # a damaged file must never be fatal: recompute it
            warnings.warn(f"{self.label} cache file {path} is unreadable ({error}); recomputing it",
                          RuntimeWarning, stacklevel=3)
            return None
        return arrays, header

    def store_arrays(self, key: str, arrays: dict, header: dict) -> Path:
        """Write ``arrays`` and ``header`` under ``key`` atomically; warn (never fail) when impossible."""
        from ..io_utils import atomic_path

        if "header" in arrays:
            raise ValueError("'header' is reserved for the JSON header")
        header = dict(header, key=key, format=self.format, checksum=array_checksum(arrays))
        buffer = io.BytesIO()
        # uncompressed: cheap to write, and a damaged payload is caught by the checksum
        np.savez(buffer, **arrays, header=np.frombuffer(json.dumps(header).encode(), dtype=np.uint8))
        path = self.path(key)
        try:
            with atomic_path(path, suffix=".tmp") as tmp:
                with open(tmp, "wb") as f:
                    f.write(buffer.getvalue())
                    f.flush()
                    os.fsync(f.fileno())
        except UserError as error:
            warnings.warn(f"could not write the {self.label} cache ({error}); continuing without it",
                          RuntimeWarning, stacklevel=3)
        return path
