"""What the report reads of a results folder, in one streaming pass over batches of rows.

A sweep of a million points is almost all Monte Carlo points (seeds x
samplers x sample counts x degrees x windows); the report never draws them one
by one. :class:`ReportData` keeps

* every row of the other methods (quadrature, representations: a few per
  (group, window, degree)), as dicts, for the tables and curves that show each;
* the MC points aggregated per curve point (scene, envmap, sampler, window,
  transport, degree, N): the values the plots and tables summarise (median and
  spread over seeds), as arrays -- 29 bytes a point, no dict;
* the point count, the scenes and the unresolved counts.

It consumes any iterable of row batches: ``pyarrow.RecordBatch`` es
(:func:`harness.sweep.results.iter_results`), pandas DataFrames, or lists of
row dicts (:func:`harness.sweep.results.read_csv`), so the memory is one batch
plus the aggregate.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

MC_KEY = ("scene", "envmap", "sampler", "window", "transport", "degree", "n_samples")
MC_VALUES = ("rel_rmse_debiased", "rel_rmse_upper", "coeff_rel_error")


class McAggregate:
    """MC points per curve point ``MC_KEY``: arrays of :data:`MC_VALUES` (NaN where empty) and ``resolved``.

    Each batch adds one code array (which curve point a row belongs to, int32) and one array per value:
    ~29 bytes a point, whatever the number of curve points; :attr:`points` sorts them by curve point once.
    """

    def __init__(self):
        self._ids: dict[tuple, int] = {}  # curve point -> code, in order of first appearance
        self._codes: list[np.ndarray] = []
        self._values = {name: [] for name in MC_VALUES + ("resolved",)}
        self._done = None

    def add_columns(self, keys: dict, values: dict) -> None:
        """Add points: ``keys`` column -> array (object or int), ``values`` column -> float array, plus
        ``resolved`` (bool array)."""
        import pandas as pd

        frame = pd.DataFrame({c: keys[c] for c in MC_KEY})
        local, uniques = pd.MultiIndex.from_frame(frame).factorize()
        remap = np.empty(len(uniques), np.int32)
        for i, key in enumerate(uniques):
            key = tuple(None if _missing(k) else (int(k) if c in ("degree", "n_samples") else k)
                        for c, k in zip(MC_KEY, key))
            remap[i] = self._ids.setdefault(key, len(self._ids))
        self._codes.append(remap[local])
        for name in MC_VALUES + ("resolved",):
            self._values[name].append(np.asarray(values[name]))
        self._done = None

    def add_rows(self, rows: list[dict]) -> None:
        if not rows:
            return
        keys = {c: np.array([r.get(c) for r in rows], dtype=object) for c in MC_KEY}
        values = {c: np.array([np.nan if r.get(c) is None else r[c] for r in rows], float) for c in MC_VALUES}
        values["resolved"] = np.array([r.get("resolved", True) is not False for r in rows], bool)
        self.add_columns(keys, values)

    @property
    def points(self) -> dict:
        """{key: {value name: array}} in order of first appearance (sorted once, on first access after adding)."""
        if self._done is None:
            codes = np.concatenate(self._codes) if self._codes else np.zeros(0, np.int32)
            self._codes = [codes]
            order = np.argsort(codes, kind="stable")  # a curve point's values stay in file order
            bounds = np.searchsorted(codes[order], np.arange(len(self._ids) + 1))
            columns = {}
            for name, parts in self._values.items():
                column = np.concatenate(parts) if parts else np.zeros(0, bool if name == "resolved" else float)
                self._values[name] = [column]
                columns[name] = column[order]
            self._done = {key: {name: columns[name][bounds[i]:bounds[i + 1]] for name in columns}
                          for key, i in self._ids.items()}
        return self._done

    def keys(self):
        return self.points.keys()

    def get(self, key):
        return self.points.get(key)

    def __len__(self) -> int:
        return sum(len(v["resolved"]) for v in self.points.values())


def _missing(value) -> bool:
    return value is None or (isinstance(value, float) and value != value) or type(value).__name__ == "NAType"


class ReportData:
    """A results folder as the report needs it (see the module docstring)."""

    def __init__(self):
        self.rows: list[dict] = []  # every non-MC diffuse row, in file order
        self.material_rows: list[dict] = []  # the rows of the material axis (material != "diffuse")
        self.mc = McAggregate()
        self.n_points = 0
        self.scenes: list[str] = []  # every scene with a point, in order of appearance
        self.groups: list[tuple] = []  # (scene, envmap) of every unshadowed point, in order of appearance
        self.unresolved = {"total": 0, "points": 0, "quadrature": 0, "per_method": {}}

    # ------------------------------------------------------------- building
    @classmethod
    def from_rows(cls, rows: list[dict]) -> "ReportData":
        data = cls()
        data.add_rows(list(rows))
        return data

    @classmethod
    def from_batches(cls, batches) -> "ReportData":
        data = cls()
        for batch in batches:
            if isinstance(batch, list):
                data.add_rows(batch)
            elif hasattr(batch, "schema"):  # pyarrow RecordBatch / Table
                data.add_batch(batch)
            else:  # a pandas DataFrame
                import pyarrow as pa

                data.add_batch(pa.Table.from_pandas(batch, preserve_index=False))
        return data

    def _count(self, methods, scenes, unresolved, envmaps=None, unshadowed=None) -> None:
        if envmaps is not None:
            known = set(self.groups)
            for pair in dict.fromkeys(zip(np.asarray(scenes, object)[unshadowed], np.asarray(envmaps, object)[unshadowed])):
                if pair not in known:
                    self.groups.append(pair)
        self.n_points += len(methods)
        self.unresolved["points"] += len(methods)
        for scene in dict.fromkeys(scenes):
            if scene not in self.scenes:
                self.scenes.append(scene)
        per = self.unresolved["per_method"]
        for method, n in zip(*np.unique(np.asarray(methods, dtype=object)[unresolved], return_counts=True)) \
                if unresolved.any() else ():
            per[method] = per.get(method, 0) + int(n)
            self.unresolved["total"] += int(n)
        self.unresolved["quadrature"] = per.get("quadrature", 0)

    def add_rows(self, rows: list[dict]) -> None:
        """Add a batch of row dicts (as :func:`harness.sweep.results.read_csv` gives them)."""
        if not rows:
            return
        glossy = [r for r in rows if (r.get("material") or "diffuse") != "diffuse"]
        if glossy:
            self._add_material_rows(glossy)
            rows = [r for r in rows if (r.get("material") or "diffuse") == "diffuse"]
            if not rows:
                return
        self._count([r["method"] for r in rows], [r["scene"] for r in rows],
                    np.array([r.get("resolved", True) is False for r in rows], bool), [r["envmap"] for r in rows],
                    np.array([r.get("transport", "unshadowed") == "unshadowed" for r in rows], bool))
        self.rows.extend(r for r in rows if r["method"] != "mc")
        self.mc.add_rows([r for r in rows if r["method"] == "mc"])

    def add_batch(self, batch) -> None:
        """Add a ``pyarrow.RecordBatch`` (or Table) of results.csv's typed columns."""
        import pyarrow as pa

        n = batch.num_rows
        if not n:
            return
        names = batch.schema.names

        def column(name, default=None):
            if name not in names:
                return np.full(n, default, object)
            return batch.column(names.index(name)).to_numpy(zero_copy_only=False)

        material = column("material", "diffuse").astype(object)
        glossy = np.array([m is not None and m != "diffuse" for m in material], bool)
        if glossy.any():
            self._add_material_rows(batch.filter(pa.array(glossy)).to_pylist())
            batch = batch.filter(pa.array(~glossy))
            n = batch.num_rows
            if not n:
                return
        methods = column("method").astype(object)
        resolved = column("resolved", True).astype(object)
        transport = column("transport", "unshadowed").astype(object)
        self._count(methods, column("scene").astype(object), np.array([v is False for v in resolved], bool),
                    column("envmap").astype(object), np.array([t is None or t == "unshadowed" for t in transport], bool))
        mc = methods == "mc"
        if (~mc).any():
            self.rows.extend(batch.filter(pa.array(~mc)).to_pylist())
        if mc.any():
            keys = {c: (column(c, "unshadowed" if c == "transport" else None))[mc] for c in MC_KEY}
            values = {c: np.asarray(column(c, np.nan)[mc], float) for c in MC_VALUES}
            values["resolved"] = np.array([v is not False for v in resolved[mc]], bool)
            self.mc.add_columns(keys, values)

    def _add_material_rows(self, rows: list[dict]) -> None:
        """Rows of the material axis: counted with the points, kept apart from the diffuse sections' rows."""
        self.n_points += len(rows)
        self.unresolved["points"] += len(rows)
        unresolved = sum(r.get("resolved", True) is False for r in rows)
        if unresolved:
            per = self.unresolved["per_method"]
            per["material"] = per.get("material", 0) + unresolved
            self.unresolved["total"] += unresolved
        self.material_rows.extend(rows)

    # ------------------------------------------------------------- reading
    def mc_samplers(self) -> list[str]:
        return list(dict.fromkeys(k[2] for k in self.mc.keys()))

    def mc_max_samples(self):
        return max((k[6] for k in self.mc.keys() if k[6] is not None), default=None)


def as_report_data(rows) -> ReportData:
    """``rows`` if it already is a :class:`ReportData`, else the data of a list of row dicts."""
    return rows if isinstance(rows, ReportData) else ReportData.from_rows(rows)


def load_report_data(folder) -> ReportData:
    """Stream a results folder: results.parquet (or an unfinished sweep's parts) in batches, else
    results.csv (folders written before the Parquet files)."""
    from ..sweep.results import PARQUET_NAME, PARTS_DIR, iter_results, open_parquet, read_csv

    folder = Path(folder)
    if (folder / PARQUET_NAME).is_file() or (folder / PARTS_DIR).is_dir():
        try:
            import pyarrow.parquet  # noqa: F401  (without it: results.csv)
        except ImportError:
            pass
        else:
            if (folder / PARQUET_NAME).is_file():
                # one row group at a time: iter_batches over the whole file read ahead (measured on 1e6 rows:
                # 180 MiB of Arrow memory at its peak, against 7 MiB a row group at a time)
                parquet = open_parquet(folder / PARQUET_NAME)
                return ReportData.from_batches(parquet.read_row_group(i) for i in range(parquet.num_row_groups))
            return ReportData.from_batches(iter_results(folder))  # an unfinished sweep: its parts
    return ReportData.from_batches([read_csv(folder / "results.csv")])
