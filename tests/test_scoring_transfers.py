"""Texel transfers: a sphere's image as one matrix product, against the per-map references and in score."""

import dataclasses

import numpy as np
import pytest

from harness.envmap import load_environment
from harness.render.output import write_exr
from harness.scoring import transfers as transfers_module
from harness.scoring.protocols import get_protocol, resize_environment
from harness.scoring.references import sphere_image, sphere_setup
from harness.scoring.transfers import cell_nodes, supports, texel_transfer, transfer_sizes

SIZE = (128, 64)  # (width, height): 7 Gauss points a cell side (cell_nodes), a transfer in ~10 s


def _rel(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b * b)))


@pytest.mark.parametrize("protocol, sphere", [("shbench", "diffuse"), ("shbench", "ggx"), ("stylelight", "ggx")])
def test_transfer_images_agree_with_the_per_map_references(protocol, sphere):
    p = dataclasses.replace(get_protocol(protocol), envmap_size=None)  # stylelight's maps at SIZE (tone-mapped)
    setup = sphere_setup(p)
    s = p.sphere(sphere)
    transfer = texel_transfer(setup, s, SIZE[1], SIZE[0])  # memoised: the score test below reuses it
    names = ("sunset", "studio") if protocol == "shbench" else ("studio",)
    envs = [p.lighting(resize_environment(load_environment(n), *SIZE)) for n in names]
    pixels, accuracy = transfer.images(np.stack([e.bitmap for e in envs]))
    assert pixels.shape == (len(names), setup.gbuffer.n_covered, 3)
    for env, image, stated in zip(envs, pixels, accuracy):
        ref = sphere_image(setup, s, env)
        # both integrate the same bilinear map: they agree within the sum of their stated accuracies
        assert _rel(image, ref.pixels) <= stated + ref.accuracy, (env.name, stated, ref.accuracy)
        assert 0 < stated < 1e-2


def test_a_constant_map_gives_the_albedo_on_the_diffuse_sphere():
    p = get_protocol("shbench")
    setup = sphere_setup(p)
    transfer = texel_transfer(setup, p.sphere("diffuse"), SIZE[1], SIZE[0])
    pixels, accuracy = transfer.images(np.ones((1,) + SIZE[::-1] + (3,)))
    np.testing.assert_allclose(pixels[0], 0.8, rtol=5e-5)  # albedo / pi x pi (the horizon's kink: Gauss cells)
    assert accuracy[0] < 1e-4
    assert transfer.matrix.shape == (setup.gbuffer.n_covered, SIZE[0] * SIZE[1])
    assert not supports(p.sphere("mirror")) and supports(p.sphere("ggx"))


def test_which_sizes_get_a_transfer_and_their_gauss_points():
    n = transfers_module.MIN_MAPS
    assert transfer_sizes({(256, 128): n, (1024, 512): 10 * n, (128, 64): n - 1}) == {(256, 128)}
    assert [cell_nodes(h, w) for w, h in ((1024, 512), (256, 128), (128, 64), (64, 32))] == [3, 3, 7, 13]


def test_score_with_transfers_agrees_with_the_per_map_references(tmp_path, monkeypatch):
    from harness.scoring.score import ScoreConfig, score

    truth, pred = tmp_path / "truth", tmp_path / "pred"
    truth.mkdir()
    pred.mkdir()
    env = resize_environment(load_environment("courtyard"), *SIZE)
    write_exr(truth / "courtyard.exr", env.bitmap)
    write_exr(pred / "courtyard-self.exr", env.bitmap)
    rng = np.random.default_rng(1)
    for i in range(3):
        noisy = env.bitmap * (1.0 + 0.2 * rng.standard_normal(env.bitmap.shape))
        write_exr(pred / f"courtyard-{i}.exr", np.roll(np.maximum(noisy, 0.0), 7 * i, axis=1).astype(np.float32))
    monkeypatch.setattr(transfers_module, "MIN_MAPS", 2)
    fast = score(truth, pred, validate=0, config=ScoreConfig(diagnose=False))
    slow = score(truth, pred, validate=0, config=ScoreConfig(diagnose=False, transfers=False))
    methods = fast.truths[0]["prediction_methods"]
    assert all(m.startswith("texel-transfer") for m in methods["diffuse"]) and "ggx" in methods
    assert fast.truths[0]["spheres"]["ggx"]["method"].startswith("texel-transfer")
    assert not any(m.startswith("texel-transfer") for m in slow.truths[0]["prediction_methods"]["ggx"])
    by_key = {(r["prediction"], r["sphere"]): r for r in slow.rows}
    for r in fast.rows:
        other = by_key[(r["prediction"], r["sphere"])]
        if r["prediction"] == "courtyard-self.exr":
            assert r["rmse"] == 0.0  # the truth and its copy go through the same transfer
            continue
        # the metric moves by no more than the images' stated accuracies allow
        bound = 3 * (r["reference_accuracy"] + other["reference_accuracy"]) * r["truth_rms"]
        assert abs(r["rmse"] - other["rmse"]) <= bound, (r["prediction"], r["sphere"])
    # the mirror has no transfer: the same lookup on both sides
    for r in fast.rows:
        if r["sphere"] == "mirror":
            assert r["rmse"] == pytest.approx(by_key[(r["prediction"], "mirror")]["rmse"], rel=1e-12)


def test_map_size_reads_headers(tmp_path):
    import mitsuba as mi

    from harness import backend
    from harness.scoring.predictions import map_size

    backend.ensure_variant()
    write_exr(tmp_path / "a.exr", np.ones((5, 12, 3), np.float32))
    mi.Bitmap(np.ones((6, 14, 3), np.float32)).write(str(tmp_path / "b.hdr"))
    (tmp_path / "c.exr").write_bytes(b"not an exr")
    assert map_size(tmp_path / "a.exr") == (12, 5)
    assert map_size(tmp_path / "b.hdr") == (14, 6)
    assert map_size(tmp_path / "c.exr") is None
