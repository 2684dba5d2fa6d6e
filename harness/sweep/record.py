"""The record stage: finished units on disk, and the streamed merge into results.csv's order.

Each finished unit is written atomically as its rows, ``parts/<unit_id>.parquet``
(typed, :func:`harness.sweep.results.write_part`), then its record,
``points/<unit_id>.json`` (config hash, timings, the group's GT records): the
record marks the unit done, so ``--resume`` skips it.
"""

from __future__ import annotations

import heapq
import json
from pathlib import Path

from .config import SweepConfig
from .plan import Unit
from .results import PARTS_DIR, part_row_count, read_part, write_part

POINTS_DIR = "points"


class UnitWriter:
    """Writes finished units on one background thread, in the order they were submitted.

    A unit's files (images, then its part, then its record) are mostly
    compression and fsync, outside the GIL, so writing
    beside the next unit's computation keeps the second core and the disk busy
    instead of the sweep waiting. A write that raises stops the writing: every
    later :meth:`submit` raises it (the executor reports those groups), and
    :meth:`close` raises it if nothing did. ``close`` waits for every unit
    submitted before it (also after Ctrl-C, so that computed units are kept).
    """

    def __init__(self, write, max_pending: int = 16):
        import queue
        import threading

        self._write, self._error, self._raised = write, None, False
        self._queue = queue.Queue(maxsize=max_pending)
        self._thread = threading.Thread(target=self._loop, name="shbench-unit-writer", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while (item := self._queue.get()) is not None:
            if self._error is None:
                try:
                    self._write(item)
                except BaseException as error:  # noqa: B036 -- re-raised in the submitting thread
                    self._error = error

    def _raise(self) -> None:
        if self._error is not None:
            self._raised = True
            raise self._error

    def submit(self, item) -> None:
        self._raise()
        self._queue.put(item)

    def close(self, raise_error: bool = True) -> None:
        self._queue.put(None)
        self._thread.join()
        if raise_error and not self._raised:
            self._raise()


def unit_file(out: Path, unit: Unit) -> Path:
    return out / POINTS_DIR / f"{unit.unit_id}.json"


def part_file(out: Path, unit: Unit) -> Path:
    return out / PARTS_DIR / f"{unit.unit_id}.parquet"


def load_unit(out: Path, unit: Unit, config_hash: str, check_part: bool = False):
    """The record of a finished unit (its rows are in its part file), or None if it must be computed.

    ``check_part``: also read the part's row count (``--resume``: a part damaged since it was written is
    computed again); the collection after the run reads parts that this run wrote or checked.
    """
    path = unit_file(out, unit)
    if not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None  # written atomically, so this is foreign damage: recompute
    if doc.get("config_hash") != config_hash or doc.get("unit_id") != unit.unit_id:
        return None
    part = part_file(out, unit)
    if not part.is_file():
        if "rows" not in doc:
            return None  # its part was removed: recompute
        write_part(part, doc["rows"])  # a unit written before the parts existed
    elif check_part and part_row_count(part) != doc.get("n_rows", len(doc.get("rows", ()))):
        return None  # a damaged or foreign part (parts are written atomically): recompute
    doc.pop("rows", None)
    return doc


def merged_rows(out: Path, units: list[Unit], config: SweepConfig):
    """Yield the rows of the finished ``units`` (parts under ``out``) in results.csv's order.

    The order is the stable sort by :func:`sort_key` of every unit's rows
    concatenated in plan order, i.e. by (key, unit index, row index). A unit's
    part is read only when its smallest key can come next (a first pass reads
    just the key columns), so at a time the merge holds the units whose key
    ranges overlap: in the sweeps :func:`plan` makes, none do, and it holds one.
    """
    key = sort_key_function(config)
    starts = []
    for index, unit in enumerate(units):
        keys = read_part(part_file(out, unit), columns=list(SORT_COLUMNS))
        if keys:
            starts.append((min(map(key, keys)), index, unit))
    starts.sort(key=lambda s: s[:2])
    heap, pending = [], iter(starts)
    following = next(pending, None)
    while heap or following is not None:
        while following is not None and (not heap or following[:2] < heap[0][:2]):
            _, index, unit = following
            rows = read_part(part_file(out, unit))
            keyed = sorted(((key(r), index, n, r) for n, r in enumerate(rows)), key=lambda e: e[:3])
            stream = iter(keyed)
            heapq.heappush(heap, (*next(stream), stream))
            following = next(pending, None)
        *_, row, stream = heap[0]
        entry = next(stream, None)
        if entry is None:
            heapq.heappop(heap)
        else:
            heapq.heapreplace(heap, (*entry, stream))
        yield row


SORT_COLUMNS = ("scene", "envmap", "material", "glossy_method", "method", "representation", "transport", "window",
                "sampler", "seed", "n_samples", "degree")  # what sort_key reads


def sort_key(row: dict, config: SweepConfig):
    """results.csv's order of a row: group, transport, method, window, sampler, seed, N, degree."""
    return sort_key_function(config)(row)


def sort_key_function(config: SweepConfig):
    """:func:`sort_key` of ``config`` with its lookup tables made once (the merge calls it per row)."""
    from .config import TRANSPORTS

    scenes = {name: i for i, name in enumerate(config.all_scenes)}
    envmaps = {name: i for i, name in enumerate(config.envmaps)}
    transports = {name: i for i, name in enumerate(TRANSPORTS)}
    samplers = {name: i for i, name in enumerate(config.samplers)}
    windows = {"quadrature": {w: i for i, w in enumerate(config.windows)},
               "mc": {w: i for i, w in enumerate(config.mc_windows)}}
    representations = {name: i for i, name in enumerate(getattr(config, "representations", ()))}
    pairs = {pair: i for i, pair in enumerate(config.material_pairs)}
    glossy = {name: i for i, name in enumerate(config.glossy_methods)}

    def key(row: dict) -> tuple:
        method = row["method"]
        scene, envmap = scenes[row["scene"]], envmaps[row["envmap"]]
        material = row.get("material") or "diffuse"
        if material != "diffuse":  # the material groups come after every diffuse group, in plan order
            degree = row["degree"]
            return (1, pairs[row["scene"], material], envmap, glossy[row["glossy_method"]],
                    -1 if degree is None else degree)
        if method == "representation":
            return (0, scene, envmap, 0, 2, representations[row["representation"]], 0, 0, 0, 0)
        quadrature = method == "quadrature"
        return (0, scene, envmap, transports[row.get("transport") or "unshadowed"],
                0 if quadrature else 1, windows["quadrature" if quadrature else "mc"][row["window"]],
                samplers.get(row["sampler"], -1), row["seed"] if row["seed"] is not None else -1,
                row["n_samples"] or 0, row["degree"])

    return key
