"""``shbench score``: lighting predictions against ground-truth HDRIs, three spheres each.

The unit of work is one truth (:class:`TruthGroup`) with the predictions
matched to it: its sphere images (cached on disk per HDRI,
:func:`harness.scoring.references.cached_sphere_image`), its exact SH
projection, and every prediction's images and metrics. A group's work is a
pure function of its inputs (:func:`score_group`, module level, so it runs on
Dask workers by name through :mod:`harness.sweep.executors`); its rows come
back to the client, which writes every file atomically.

Rows (:data:`COLUMNS`, one per prediction and sphere): identity (truth,
prediction, kind, convention, degree, protocol, sphere, material), the
metrics of :mod:`harness.scoring.metrics` on the values the protocol compares
(linear HDR, or tone-mapped), ``si_scale`` (the closed-form scale),
``truth_rms`` and ``truth_peak`` (the truth image's RMS, in the normalisation of
the protocol's ``rmse``, and its PSNR peak),
``reference_accuracy`` (the larger of the two images' stated relative
accuracies: the resolution of the score; an error at or below it is written
as a bound) and, for SH predictions, ``irradiance_l2_rel_rmse`` (the
diffuse sphere's relative RMSE from bands l <= 2 alone, prediction against
the truth's exact projection: what a Lambertian object can reveal),
``odd_high_rel_error`` (the relative error of the odd bands l >= 3, which
Â_l = 0 makes invisible to it) and ``coefficient_rel_error``. Per band
errors go to bands.csv (one row per SH prediction and band).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..errors import UserError
from . import metrics as metrics_module
from .metrics import METRICS

FLOAT32_RESOLUTION = 1.2e-7  # float32 rounding of the images: the floor of any stated accuracy

IDENTITY = ("truth", "prediction", "kind", "convention", "degree", "protocol", "sphere", "material")
VALUES = METRICS + ("si_scale", "truth_rms", "truth_peak", "reference_accuracy", "truth_accuracy", "prediction_accuracy",
                    "irradiance_l2_rel_rmse", "odd_high_rel_error", "coefficient_rel_error")
COLUMNS = IDENTITY + VALUES
INTEGER_COLUMNS = ("degree",)
BAND_COLUMNS = ("truth", "prediction", "l", "rel_error", "truth_norm", "error_norm", "visible_to_lambertian")


@dataclass(frozen=True)
class TruthGroup:
    """One truth and its predictions: the executor's unit (``scene``/``envmap``/``label`` name it in failures)."""

    truth: object  # harness.scoring.predictions.Truth
    predictions: tuple  # of PredictionFile
    validate: bool = False
    scene: str = "score"
    diagnose: frozenset = frozenset()  # names of the SH predictions to diagnose

    @property
    def envmap(self) -> str:
        return self.truth.stem

    @property
    def label(self) -> str:
        return f"score/{self.truth.stem}"


@dataclass(frozen=True)
class ScoreConfig:
    """What every group needs: the protocol's name, the coefficients' convention, the validation settings."""

    protocol: str = "shbench"
    convention: str | None = None
    diagnose: bool = True
    diagnose_limit: int = 50
    validate_spp: int = 256
    validate_passes: int = 4
    validate_subpixel: int = 4
    transfers: bool = True
    transfer_sizes: frozenset = frozenset()  # map sizes (width, height) scored through texel transfers


MAP_BATCH = 64  # maps loaded and imaged at once in a group (a batch of matrix products with transfers)


def map_images(setup, protocol, envs, sizes=frozenset()) -> list[dict]:
    """[{sphere name: SphereImage}] of the lit Environments ``envs``.

    A map whose size is in ``sizes`` (and whose ``to_world`` is the identity)
    goes through the sphere's texel transfer
    (:func:`harness.scoring.transfers.texel_transfer`, one matrix product for all
    of them); every other image is :func:`harness.scoring.references.cached_sphere_image`.
    """
    from .references import SphereImage, cached_sphere_image
    from .transfers import supports, texel_transfer

    out = [{} for _ in envs]
    identity = np.eye(3)
    for s in protocol.spheres:
        by_size = {}
        for i, env in enumerate(envs):
            size = (env.width, env.height)
            if size in sizes and supports(s) and np.array_equal(env.to_world, identity):
                by_size.setdefault(size, []).append(i)
            else:
                out[i][s.name] = cached_sphere_image(setup, s, env)
        for (width, height), index in by_size.items():
            t0 = time.perf_counter()
            transfer = texel_transfer(setup, s, height, width)
            pixels, accuracy = transfer.images(np.stack([envs[i].bitmap for i in index]))
            seconds = (time.perf_counter() - t0) / len(index)
            for k, i in enumerate(index):
                out[i][s.name] = SphereImage(pixels[k], float(accuracy[k]), transfer.method, seconds,
                                             transfer.cache_hit)
    return out


# --------------------------------------------------------------------------- one group


def score_group(group: TruthGroup, units, config: ScoreConfig):
    """Score every prediction of ``group``: yields one dict {"rows", "bands", "truth", "diagnoses", "errors"}."""
    from ..envmap.io import load_latlong
    from ..projection import project
    from . import predictions as predictions_module
    from .protocols import get_protocol
    from .references import sh_transfer, sphere_setup

    protocol = get_protocol(config.protocol)
    setup = sphere_setup(protocol)
    t0 = time.perf_counter()
    truth_env = load_latlong(group.truth.path, name=group.truth.stem)
    scene_env = protocol.prepare(truth_env)  # linear: the projection and the diagnosis
    lit_env = protocol.lighting(truth_env)  # what the spheres are rendered under (tone-mapped where it says so)
    truth_images = map_images(setup, protocol, [lit_env], config.transfer_sizes)[0]
    truth_seconds = time.perf_counter() - t0
    errors, sh = [], {}
    for p in units:  # coefficient files first (small): the projection needs their largest degree
        if p.kind == "sh":
            try:
                sh[p.name] = predictions_module.load_sh(p.path, config.convention)
            except UserError as error:  # bad input stops the run (exit 2), naming the file
                raise UserError(f"prediction {p.name}: {error}") from None
    degrees = [x.degree for x in sh.values()]
    projection = project(scene_env, max([2] + degrees)).values if degrees else None
    transfers = {}
    rows, bands, diagnoses, done, waiting = [], [], [], [], []
    methods = {s.name: {} for s in protocol.spheres}  # how the predictions' images were made: {method: count}

    def used(name, method):
        methods[name][method] = methods[name].get(method, 0) + 1

    def flush():  # the waiting maps' images, a batch at a time (one matrix product per sphere with transfers)
        images = map_images(setup, protocol, [item[1] for item in waiting], config.transfer_sizes)
        for (p, _, extra, degree, convention), image in zip(waiting, images):
            for name, img in image.items():
                used(name, img.method)
            done.append((p, {k: v.pixels for k, v in image.items()}, {k: v.accuracy for k, v in image.items()},
                         extra, degree, convention))
        waiting.clear()

    for p in units:
        if p.kind != "sh":
            try:
                prediction = predictions_module.load_envmap(p.path)
            except UserError as error:
                raise UserError(f"prediction {p.name}: {error}") from None
            waiting.append((p, protocol.lighting(prediction), {}, None, ""))
        else:
            prediction = sh[p.name]
            c = prediction.values
            degree, convention = prediction.degree, prediction.convention
            extra, band_rows = _sh_extras(p, c, projection, setup, protocol, transfers)
            bands.extend(band_rows)
            if p.name in group.diagnose:
                diagnoses.append(_diagnose(p, c, projection, scene_env, convention))
            if protocol.sh_as_map:  # a tone map is not linear in the lighting: the SH radiance as a map first
                waiting.append((p, protocol.sh_lighting(c), extra, degree, convention))
            else:
                pixels, accuracy = {}, {}
                for s in protocol.spheres:
                    key = (s.name, degree)
                    if key not in transfers:
                        transfers[key] = sh_transfer(setup, s, degree)
                    pixels[s.name] = transfers[key].shade(c)
                    accuracy[s.name] = transfers[key].accuracy
                    used(s.name, f"sh-transfer/{transfers[key].method}")
                done.append((p, pixels, accuracy, extra, degree, convention))
        if len(waiting) >= MAP_BATCH:
            flush()
    flush()
    for s in protocol.spheres:  # every prediction of the sphere at once
        if not done:
            break
        y = np.asarray(truth_images[s.name].pixels, np.float64)
        x = np.stack([np.asarray(item[1][s.name], np.float64) for item in done])
        values = metrics_module.image_metrics_batch(y, x, convention=protocol.metric_convention)
        truth_acc = max(float(truth_images[s.name].accuracy), FLOAT32_RESOLUTION)
        truth_rms = float(values["truth_rms"])  # in the normalisation of the protocol's rmse
        truth_peak = float(y.max()) if y.size else 0.0
        for i, (p, pixels, accuracy, extra, degree, convention) in enumerate(done):
            a = float(accuracy[s.name])
            pred_acc = max(a if math.isfinite(a) else 0.0, FLOAT32_RESOLUTION)
            rows.append({"truth": group.truth.stem, "prediction": p.name, "kind": p.kind, "convention": convention,
                         "degree": degree, "protocol": protocol.name, "sphere": s.name, "material": s.text(),
                         **{m: float(values[m][i]) for m in METRICS}, "si_scale": float(values["scale"][i]),
                         "truth_rms": truth_rms, "truth_peak": truth_peak,
                         "reference_accuracy": max(truth_acc, pred_acc), "truth_accuracy": truth_acc,
                         "prediction_accuracy": pred_acc, **extra})
    info = {"truth": group.truth.stem, "path": group.truth.path, "seconds": truth_seconds,
            "spheres": {name: {"accuracy": img.accuracy, "method": img.method, "cache_hit": img.cache_hit,
                               "seconds": img.seconds} for name, img in truth_images.items()},
            "predictions": len(units), "prediction_methods": methods}
    if group.validate:
        from .validate import validate_references

        info["validation"] = validate_references(protocol, lit_env, spp=config.validate_spp,
                                                 passes=config.validate_passes, subpixel=config.validate_subpixel)
        for name, image in truth_images.items():  # Mitsuba judged the per-map reference: the transfer against it
            if image.method.startswith("texel-transfer") and name in info["validation"]:
                from .references import sphere_image

                ref = sphere_image(setup, protocol.sphere(name), lit_env)
                info["validation"][name].update({
                    "transfer_rel_diff": _rel_diff(image.pixels, ref.pixels), "transfer_accuracy": image.accuracy,
                    "per_map_reference_accuracy": ref.accuracy})
    yield {"rows": rows, "bands": bands, "truth": info, "diagnoses": diagnoses, "errors": errors}


def _rel_diff(a, b) -> float:
    scale = math.sqrt(float(np.mean(np.square(b))))
    return math.sqrt(float(np.mean(np.square(np.asarray(a) - np.asarray(b))))) / scale if scale > 0 else 0.0


def _band_index(n: int) -> np.ndarray:
    from ..conventions import sh_lm

    return np.array([sh_lm(i)[0] for i in range(n)])


def _sh_extras(p, c, projection, setup, protocol, transfers):
    """The SH-only columns and the per-band rows of one prediction."""
    from ..render.transfer import unshadowed_transfer

    k = c.shape[0]
    t = projection[:k]
    bands = _band_index(k)
    norm = float(np.linalg.norm(t))
    rows = []
    for l in range(int(bands.max()) + 1):
        sel = bands == l
        e = float(np.linalg.norm(c[sel] - t[sel]))
        tn = float(np.linalg.norm(t[sel]))
        rows.append({"truth": p.truth, "prediction": p.name, "l": l, "rel_error": e / tn if tn > 0 else math.nan,
                     "truth_norm": tn, "error_norm": e, "visible_to_lambertian": l <= 2 or l % 2 == 0})
    odd = (bands >= 3) & (bands % 2 == 1)
    odd_t = float(np.linalg.norm(t[odd]))
    odd_rel = float(np.linalg.norm(c[odd] - t[odd])) / odd_t if odd.any() and odd_t > 0 else math.nan
    key = ("lambert-l2", 2)
    if key not in transfers:
        from .references import SHTransfer

        matrix = unshadowed_transfer(setup.gbuffer, 2).matrix.astype(np.float64)
        transfers[key] = SHTransfer(matrix, 0.0, "exact (Â_l), l <= 2")
    low = min(k, 9)
    e_pred = transfers[key].shade(c[:low])
    e_true = transfers[key].shade(projection[:9])
    scale = math.sqrt(float(np.mean(e_true * e_true)))
    irr = math.sqrt(float(np.mean((e_pred - e_true) ** 2))) / scale if scale > 0 else math.nan
    extra = {"irradiance_l2_rel_rmse": irr, "odd_high_rel_error": odd_rel,
             "coefficient_rel_error": float(np.linalg.norm(c - t)) / norm if norm > 0 else math.nan}
    return extra, rows


def _diagnose(p, c, projection, env, convention) -> dict:
    """The hypothesis-testing diagnosis of one SH prediction (:func:`harness.scoring.diagnosis.diagnose_prediction`)."""
    from .diagnosis import diagnose_prediction

    try:
        d = diagnose_prediction(c, projection, truth_env=env, convention=convention or None)
    except (ValueError, UserError) as error:
        return {"prediction": p.name, "truth": p.truth, "hypothesis": "error", "warning": str(error)}
    return {"prediction": p.name, "truth": p.truth, "hypothesis": d.hypothesis, "warning": d.warning(),
            "text": d.text(), "improvement": float(d.improvement) if math.isfinite(d.improvement) else None,
            "parameters": {k: (float(v) if isinstance(v, (int, float, np.floating)) else str(v))
                           for k, v in d.parameters.items()},
            "given": float(d.given), "residual": float(d.residual)}


# --------------------------------------------------------------------------- the whole run


@dataclass
class ScoreResult:
    """Everything a score run produced: rows, band rows, per-truth records, diagnoses, the set's summary."""

    protocol: object
    rows: list = field(default_factory=list)
    bands: list = field(default_factory=list)
    truths: list = field(default_factory=list)
    diagnoses: list = field(default_factory=list)
    errors: list = field(default_factory=list)
    unmatched: list = field(default_factory=list)
    failures: list = field(default_factory=list)
    seconds: float = 0.0
    executor: dict = field(default_factory=dict)
    sh_predictions: int = 0

    def summary(self) -> dict:
        """{sphere: {metric: SetSummary}} over every prediction (computed once)."""
        key = len(self.rows)
        if getattr(self, "_summary", (None, None))[0] == key:
            return self._summary[1]
        out = {}
        for s in self.protocol.spheres:
            rows = [r for r in self.rows if r["sphere"] == s.name]
            out[s.name] = {m: metrics_module.summarize([r[m] for r in rows]) for m in METRICS}
        self._summary = (key, out)
        return out

    def failed_thresholds(self, thresholds: dict) -> list[str]:
        """The ``--fail-above`` limits the set's mean exceeds, as sentences (empty: none)."""
        summary = self.summary()
        failed = []
        for key, limit in thresholds.items():
            sphere, _, metric = key.rpartition(".")
            for s, by_metric in summary.items():
                if sphere and s != sphere:
                    continue
                mean = by_metric[metric].mean
                if math.isfinite(mean) and mean > limit:
                    failed.append(f"{s} {metric} mean {mean:.6g} > {limit:g}")
        return failed


def _transfer_sizes(protocol, truths, predictions) -> frozenset:
    """The map sizes of the run with enough images for texel transfers (:func:`harness.scoring.transfers.transfer_sizes`).

    Counted from the files' headers, after the protocol's resize: every truth
    and envmap prediction, and the SH predictions a protocol writes as maps.
    """
    from .predictions import map_size
    from .transfers import transfer_sizes

    counts = {}

    def count(size):
        if size is not None:
            counts[size] = counts.get(size, 0) + 1

    def prepared(path):
        return tuple(protocol.envmap_size) if protocol.envmap_size else map_size(path)

    for t in truths:
        count(prepared(t.path))
    for p in predictions:
        if p.kind != "sh":
            count(prepared(p.path))
        elif protocol.sh_as_map:
            count(tuple(protocol.envmap_size or (256, 128)))
    return transfer_sizes(counts)


def parse_thresholds(items, protocol) -> dict:
    """``METRIC=VALUE`` or ``SPHERE.METRIC=VALUE`` texts -> {key: float}; bad text is a UserError."""
    out = {}
    spheres = [s.name for s in protocol.spheres]
    for item in items or ():
        key, sep, value = str(item).partition("=")
        key = key.strip()
        sphere, _, metric = key.rpartition(".")
        if not sep or metric not in METRICS or (sphere and sphere not in spheres):
            raise UserError(f"--fail-above {item!r}: expected METRIC=VALUE or SPHERE.METRIC=VALUE with METRIC one "
                            f"of {', '.join(METRICS)} and SPHERE one of {', '.join(spheres)}")
        try:
            limit = float(value)
        except ValueError:
            raise UserError(f"--fail-above {item!r}: {value!r} is not a number") from None
        if not math.isfinite(limit):
            raise UserError(f"--fail-above {item!r}: the limit must be finite")
        out[key] = limit
    return out


def validation_sample(count: int, n: int) -> list[int]:
    """Indices of ``n`` truths of ``count``, evenly spread (the first always included)."""
    if n <= 0 or count == 0:
        return []
    return sorted({int(round(i * (count - 1) / max(1, n - 1))) for i in range(min(n, count))})


def score(truths, predictions_folder, *, protocol: str = "shbench", convention: str | None = None,
          executor=None, validate: int = 1, config: ScoreConfig | None = None, progress=None) -> ScoreResult:
    """Score every prediction under ``predictions_folder`` against the truths it matches.

    Parameters
    ----------
    truths : path or list of paths
        EXR/HDR files or folders of them (:func:`harness.scoring.predictions.find_truths`).
    predictions_folder : path
        Folder of predictions matched by file stem (:mod:`harness.scoring.predictions`).
    protocol : str
        A registered protocol (:mod:`harness.scoring.protocols`).
    convention : str, optional
        The convention of coefficient files that do not state theirs (``gate --convention``'s names).
    executor : LocalExecutor or DaskExecutor, optional
        Where the per-truth groups run (:mod:`harness.sweep.executors`); default in process.
    validate : int
        How many truths (evenly spread) get the Mitsuba z-test of their references.
    config : ScoreConfig, optional
        ``diagnose_limit``: at most this many SH predictions, evenly spread over
        the set, get the hypothesis-testing diagnosis (about a second or two
        each with the engines' pipelines on the true map); the report says how
        many of how many were diagnosed.
    """
    from ..sweep.executors import LocalExecutor
    from .predictions import find_predictions, find_truths
    from .protocols import get_protocol

    t0 = time.perf_counter()
    proto = get_protocol(protocol)
    config = config or ScoreConfig(protocol=proto.name, convention=convention)
    truth_list = find_truths(truths)
    matched, unmatched = find_predictions(predictions_folder, truth_list)
    by_truth = {}
    for p in matched:
        by_truth.setdefault(p.truth, []).append(p)
    used = [t for t in truth_list if t.stem in by_truth]
    if config.transfers:
        config = replace(config, transfer_sizes=_transfer_sizes(proto, used, matched))
    check = set(validation_sample(len(used), int(validate)))
    sh_names = [p.name for p in matched if p.kind == "sh"]
    limit = min(len(sh_names), config.diagnose_limit) if config.diagnose else 0
    diagnosed = frozenset(sh_names[i] for i in validation_sample(len(sh_names), limit))
    tasks = [(TruthGroup(t, tuple(by_truth[t.stem]), i in check,
                         diagnose=frozenset(p.name for p in by_truth[t.stem] if p.name in diagnosed)),
              tuple(by_truth[t.stem]), config) for i, t in enumerate(used)]
    result = ScoreResult(proto, unmatched=unmatched, sh_predictions=len(sh_names))
    executor = executor or LocalExecutor()
    result.executor = executor.describe()

    def collect(item):
        result.rows.extend(item["rows"])
        result.bands.extend(item["bands"])
        result.truths.append(item["truth"])
        result.diagnoses.extend(item["diagnoses"])
        result.errors.extend(item["errors"])
        if progress is not None:
            progress(f"{item['truth']['truth']}: {item['truth']['predictions']} predictions")

    failures = executor.run(tasks, collect, compute=score_group)
    result.failures = [f"{f.envmap}: {f.error}" for f in failures]
    order = {t.stem: i for i, t in enumerate(used)}
    sphere_order = {s.name: i for i, s in enumerate(proto.spheres)}
    result.rows.sort(key=lambda r: (order.get(r["truth"], 0), r["prediction"], sphere_order.get(r["sphere"], 0)))
    result.bands.sort(key=lambda r: (order.get(r["truth"], 0), r["prediction"], r["l"]))
    result.truths.sort(key=lambda r: order.get(r["truth"], 0))
    result.diagnoses.sort(key=lambda r: (order.get(r["truth"], 0), r["prediction"]))
    result.seconds = time.perf_counter() - t0
    return result


# --------------------------------------------------------------------------- files


def arrow_table(rows, metadata: dict | None = None):
    """The rows as a typed Arrow table: degree int64, metrics float64, the rest strings (empty cells null)."""
    import json

    import pyarrow as pa

    def kind(c):
        if c in INTEGER_COLUMNS:
            return pa.int64()
        if c in VALUES:
            return pa.float64()
        return pa.string()

    def clean(v):
        return None if (isinstance(v, float) and not math.isfinite(v)) else v

    schema = pa.schema([pa.field(c, kind(c)) for c in COLUMNS],
                       metadata={b"shbench.score": json.dumps(metadata or {}).encode()})
    return pa.Table.from_arrays([pa.array([clean(r.get(c)) for r in rows], type=kind(c)) for c in COLUMNS],
                                schema=schema)


def write_results(result: ScoreResult, output) -> dict:
    """results.csv, results.parquet, bands.csv, score.json, summary.md and report.html in ``output``, atomically."""
    import pyarrow.parquet as pq

    from ..io_utils import atomic_path, write_json_atomic, write_text_atomic
    from .report import report_html, summary_markdown

    out = Path(output)
    if out.exists() and not out.is_dir():
        raise UserError(f"-o {out} is a file; give a folder for the score's files")
    document = score_document(result)
    from ..sweep.results import rows_to_csv

    write_text_atomic(out / "results.csv", rows_to_csv(result.rows, COLUMNS))
    with atomic_path(out / "results.parquet") as tmp:
        pq.write_table(arrow_table(result.rows, {"protocol": result.protocol.name}), tmp)
    write_text_atomic(out / "bands.csv", rows_to_csv(result.bands, BAND_COLUMNS))
    write_json_atomic(out / "score.json", document)
    write_text_atomic(out / "summary.md", summary_markdown(result))
    write_text_atomic(out / "report.html", report_html(result))
    return document


def score_document(result: ScoreResult) -> dict:
    """score.json: the protocol, the set's summary, per-truth records, diagnoses, errors."""
    from .. import __version__

    return {"api_version": 1, "shbench": __version__, "protocol": result.protocol.name,
            "protocol_text": result.protocol.describe(), "seconds": result.seconds, "executor": result.executor,
            "predictions": len({(r["truth"], r["prediction"]) for r in result.rows}),
            "summary": {s: {m: v.to_json() for m, v in by.items()} for s, by in result.summary().items()},
            "truths": result.truths, "diagnoses": result.diagnoses, "errors": result.errors,
            "unmatched": result.unmatched, "failures": result.failures}
