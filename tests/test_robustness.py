"""Bad input, faults and reproducibility: clear one-line errors, nothing computed is lost."""

import errno
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import OpenEXR
import pytest

from harness.cli import main
from harness.errors import UserError

SHBENCH = [sys.executable, "-m", "harness.cli"]
TINY_SWEEP = """
name = "robust"
envmaps = ["studio", "sunset"]
scenes = ["sphere"]
degrees = [0, 1, 2]
seeds = 2
[mc]
samplers = ["uniform", "sobol"]
samples = [100, 1000]
[ground_truth]
spp = 16
resolution = 16
[report]
image_degrees = [2]
"""


def one_line_error(capsys, argv, message, code=2):
    assert main(argv) == code
    err = capsys.readouterr().err
    assert message in err, err
    assert "Traceback" not in err and err.strip().count("\n") == 0, err
    return err


def write_exr(path, rgb):
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                 {"RGB": np.ascontiguousarray(rgb, dtype=np.float32)}).write(str(path))
    return path


def run_cli(args, env=None, **kwargs):
    full_env = dict(os.environ, **(env or {}))
    return subprocess.run(SHBENCH + args, capture_output=True, text=True, env=full_env, timeout=600, **kwargs)


# ------------------------------------------------------------------ envmaps
@pytest.mark.parametrize("make,message", [
    (lambda p: None, "does not exist"),
    (lambda p: p.write_bytes(b"not an image at all"), "cannot read EXR"),
    (lambda p: write_exr(p, np.ones((8, 8, 3))), "must be 2:1"),
    (lambda p: write_exr(p, np.full((4, 8, 3), np.nan)), "32 invalid texels (32 NaN"),
    (lambda p: write_exr(p, np.ones((1, 2, 3))), "2 x 1 texels is too small"),
    (lambda p: write_exr(p, np.full((4, 8, 3), 3e38)), "beyond 1e+18"),
])
def test_envmap_errors_through_the_cli(tmp_path, capsys, make, message):
    path = tmp_path / "map.exr"
    make(path)
    one_line_error(capsys, ["project", str(path), "--degree", "2"], message)


def test_zero_size_image(tmp_path, capsys):
    from PIL import Image

    path = tmp_path / "empty.png"
    Image.new("RGB", (1, 1)).save(path)
    data = bytearray(path.read_bytes())
    data[16:24] = b"\x00" * 8  # width = height = 0 in the IHDR chunk
    path.write_bytes(bytes(data))
    one_line_error(capsys, ["project", str(path), "--degree", "1"], "cannot read image")


def test_cross_cubemap_wrong_aspect(tmp_path, capsys):
    path = write_exr(tmp_path / "cross.exr", np.ones((10, 10, 3)))
    one_line_error(capsys, ["project", f"cube:{path}", "--degree", "1"], "cross cubemap must be 4:3")


def test_sanitize_clamps_and_reports(tmp_path, capsys):
    rgb = np.ones((8, 16, 3))
    rgb[1, 2] = -5
    rgb[3, 4, 0] = np.inf
    path = write_exr(tmp_path / "bad.exr", rgb)
    with pytest.warns(UserWarning, match="2 NaN/infinite/negative texels set to 0"):
        assert main(["project", str(path), "--degree", "1", "--sanitize"]) == 0
    # and the CLI prints warnings as one line
    result = run_cli(["project", str(path), "--degree", "1", "--sanitize"])
    assert result.returncode == 0
    assert result.stderr.strip().startswith("shbench: warning: envmap") and result.stderr.count("\n") == 1


def test_a_sun_at_1e6_works(tmp_path, capsys, variant):
    rgb = np.full((32, 64, 3), 0.5)
    rgb[5, 7] = 1e6
    path = write_exr(tmp_path / "sun.exr", rgb)
    assert main(["project", str(path), "--degree", "4", "--method", "mc", "--sampler", "importance",
                 "--samples", "1000"]) == 0
    assert "coefficients" in capsys.readouterr().out


def test_envmap_loader_fuzz(tmp_path):
    """Random bytes and random small images: a clean UserError or a valid Environment, nothing else."""
    from harness.envmap import Environment, load_environment

    rng = np.random.default_rng(2024)
    valid = 0
    for k in range(60):
        suffix = [".exr", ".png", ".jpg", ".hdr", ""][k % 5]
        path = tmp_path / f"fuzz{k}{suffix}"
        kind = k % 3
        if kind == 0:
            path.write_bytes(rng.bytes(int(rng.integers(0, 4096))))
        elif kind == 1:
            h = int(rng.integers(1, 9))
            w = int(rng.choice([2 * h, h, 2 * h + 1]))
            values = rng.normal(1, 2, (h, w, 3)) if k % 2 else rng.uniform(0, 3, (h, w, 3))
            write_exr(path.with_suffix(".exr"), values)
            path = path.with_suffix(".exr")
        else:
            good = tmp_path / "good.exr"
            write_exr(good, rng.uniform(0, 1, (4, 8, 3)))
            data = bytearray(good.read_bytes())
            for _ in range(int(rng.integers(1, 20))):
                data[int(rng.integers(0, len(data)))] = int(rng.integers(0, 256))
            path.write_bytes(bytes(data[: int(rng.integers(1, len(data) + 1))]))
        try:
            env = load_environment(path)
        except UserError as error:
            assert str(error) and "\n" not in str(error)
        else:
            assert isinstance(env, Environment) and np.isfinite(env.bitmap).all() and (env.bitmap >= 0).all()
            valid += 1
    assert valid >= 1


# --------------------------------------------------------------------- meshes
def scene_with_mesh(tmp_path, mesh_text: str) -> Path:
    (tmp_path / "m.obj").write_text(mesh_text)
    scene = tmp_path / "s.toml"
    scene.write_text('name = "s"\n[mesh]\ntype = "file"\npath = "m.obj"\n[camera]\nresolution = [16, 16]\n')
    return scene


TETRA = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"


@pytest.mark.parametrize("text,message", [
    ("# nothing here\n", "contains no triangles"),
    ("v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n", "NaN or infinite"),
    ("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n", "only degenerate"),
])
def test_bad_meshes(tmp_path, capsys, text, message):
    scene = scene_with_mesh(tmp_path, text)
    one_line_error(capsys, ["render", "--scene", str(scene), "--envmap", "studio", "--degree", "1", "--spp", "2",
                            "-o", str(tmp_path / "out")], message)


def test_missing_mesh_file(tmp_path, capsys):
    scene = tmp_path / "s.toml"
    scene.write_text('name = "s"\n[mesh]\ntype = "file"\npath = "gone.obj"\n')
    one_line_error(capsys, ["render", "--scene", str(scene), "--envmap", "studio", "--degree", "1"],
                   "path must be an existing file")


def test_degenerate_triangles_dropped_non_manifold_warned_normals_computed(tmp_path):
    from harness.scene.meshes import load_mesh_file

    path = tmp_path / "m.obj"
    path.write_text(TETRA + "v 5 5 5\nf 1 1 2\nf 1 2 5\n")  # one zero-area face, one dangling face
    with pytest.warns(UserWarning) as record:
        mesh = load_mesh_file(path)
    messages = " ".join(str(w.message) for w in record)
    assert "dropped 1 degenerate" in messages and "not a closed" in messages
    assert mesh.faces.shape[0] == 5
    np.testing.assert_allclose(np.linalg.norm(mesh.normals, axis=1), 1.0, atol=1e-6)


# ----------------------------------------------------------------- parameters
@pytest.mark.parametrize("argv,message", [
    (["project", "city", "--degree", "-1"], "degree must be in [0, 256]"),
    (["project", "city", "--degree", "5000"], "degree must be in [0, 256]"),
    (["project", "city", "--degree", "2", "--method", "mc", "--samples", "-5"], "samples must be integers"),
    (["render", "--scene", "sphere", "--envmap", "studio", "--degree", "1", "--spp", "0"], "spp must be"),
    (["render", "--scene", "sphere", "--envmap", "studio", "--degree", "1", "--resolution", "0"], "resolution"),
    (["render", "--scene", "nosuch", "--envmap", "studio", "--degree", "1"], "sphere"),
    (["render", "--scene", "sphere", "--envmap", "nosuch", "--degree", "1"], "city, courtyard"),
    (["sweep", "--quick", "-o", ""], "-o/--output is an empty path"),
    (["project", "city", "--degree", "1", "-o", ""], "-o/--output is an empty path"),
    (["compare", ".", ".", "--top", "-5"], "--top must be >= 0"),
    (["bench", "--threads", "100000", "--only", "shade/512x512/L2"], "--threads must be in 1..1024"),
    (["bench", "-o", ".", "--only", "shade/512x512/L2"], "-o . is a folder; name the JSON file"),
    (["project", "harness", "--degree", "1"], "envmap file harness is a folder, not a file"),
    (["project", "", "--degree", "1"], "an envmap name is empty"),
    (["sweep", "harness", "-o", "/nonexistent/x"], "sweep config harness is a folder, not a file"),
])
def test_parameter_errors(capsys, argv, message):
    one_line_error(capsys, argv, message)


def test_unknown_choice_lists_valid_ones(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["project", "city", "--degree", "1", "--sampler", "bogus"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "choose from 'uniform', 'stratified', 'sobol', 'importance'" in err
    assert err.strip().count("\n") == 0 and "shbench project --help" in err, err  # one line, not the usage block


def test_degree_beyond_band_limit_warns(tmp_path, capsys):
    path = write_exr(tmp_path / "small.exr", np.ones((8, 16, 3)))
    with pytest.warns(UserWarning, match=r"exceeds the 16x8 map's band limit \(7\)"):
        assert main(["project", str(path), "--degree", "9"]) == 0


def test_threads_env_must_be_positive():
    result = run_cli(["project", "studio", "--degree", "1", "--method", "mc", "--samples", "10"],
                     env={"SHBENCH_THREADS": "zero"})
    assert result.returncode == 2 and "SHBENCH_THREADS must be an integer in 1..1024" in result.stderr


# ---------------------------------------------------------------- environment
def test_output_folder_not_writable(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("I am a file, not a folder")
    one_line_error(capsys, ["project", "studio", "--degree", "1", "-o", str(blocker / "c.json")], "cannot write")


def test_no_write_permission(tmp_path, capsys, monkeypatch):
    import harness.io_utils as io_utils

    def refuse(*args, **kwargs):
        raise PermissionError(errno.EACCES, "Permission denied")

    monkeypatch.setattr(io_utils.tempfile, "mkstemp", refuse)
    one_line_error(capsys, ["project", "studio", "--degree", "1", "-o", str(tmp_path / "c.json")],
                   "no permission to write in")


def test_disk_full_keeps_the_previous_result(tmp_path, capsys, monkeypatch):
    import harness.io_utils as io_utils

    out = tmp_path / "c.json"
    assert main(["project", "studio", "--degree", "1", "-o", str(out)]) == 0
    before = out.read_bytes()

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(io_utils.os, "fsync", full)
    one_line_error(capsys, ["project", "studio", "--degree", "2", "-o", str(out)], "No space left on device")
    assert out.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["c.json"]  # no temporary file left behind


@pytest.mark.slow
def test_ctrl_c_keeps_partial_results_and_resume_finishes(tmp_path):
    config = tmp_path / "tiny.toml"
    config.write_text(TINY_SWEEP)
    cache = {"SHBENCH_CACHE_DIR": str(tmp_path / "cache")}
    reference = run_cli(["sweep", str(config), "-o", str(tmp_path / "ref"), "--quiet"], env=cache)
    assert reference.returncode == 0, reference.stderr
    out = tmp_path / "out"
    process = subprocess.Popen(SHBENCH + ["sweep", str(config), "-o", str(out), "--quiet"],
                               env=dict(os.environ, **cache), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 300
    while time.time() < deadline and len(list((out / "points").glob("*.json"))) < 2:
        time.sleep(0.05)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=300)
    finished = len(list((out / "points").glob("*.json")))
    if process.returncode == 0:  # it raced to the end before the signal: nothing to resume
        assert finished == 10
    else:
        # 130, or a death by SIGINT (-2, which a shell also reports as 130): when the KeyboardInterrupt
        # unwinds through code run from a string (exec(str), as some lazily imported modules do), CPython
        # marks it unhandled even though shbench caught it, and `python -m` then re-raises SIGINT at exit.
        # The signal may also land after the last point, before the process exits.
        assert process.returncode in (130, -signal.SIGINT), process.returncode
        assert "interrupted; finished results are kept" in err
        assert "Traceback" not in err
        assert 2 <= finished <= 10
    resumed = run_cli(["sweep", str(config), "-o", str(out), "--resume", "--quiet"], env=cache)
    assert resumed.returncode == 0, resumed.stderr
    assert (out / "results.csv").read_bytes() == (tmp_path / "ref" / "results.csv").read_bytes()


def test_two_renders_writing_one_cache_at_once(tmp_path):
    from harness.render.groundtruth import GroundTruthCache

    cache = tmp_path / "cache"
    args = ["render", "--scene", "sphere", "--envmap", "studio", "--degree", "1", "--spp", "64", "--resolution", "24",
            "--cache-dir", str(cache)]
    procs = [subprocess.Popen(SHBENCH + args + ["-o", str(tmp_path / f"o{i}")], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for i in range(2)]
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    entries = list(cache.rglob("*"))
    files = [p for p in entries if p.is_file()]
    assert len(files) == 1 and files[0].suffix == ".npz"  # one entry, no temporary leftovers
    assert GroundTruthCache(cache).load(files[0].stem) is not None  # and it is intact
    a = (tmp_path / "o0" / "metrics.json").read_text()
    b = (tmp_path / "o1" / "metrics.json").read_text()
    assert '"rel_rmse"' in a and '"rel_rmse"' in b


# ------------------------------------------------------------ reproducibility
@pytest.mark.slow
def test_results_are_bitwise_identical_across_runs_and_thread_counts(tmp_path):
    config = tmp_path / "tiny.toml"
    config.write_text(TINY_SWEEP)
    tables = []
    for threads in ("1", "2", "2"):
        env = {"SHBENCH_CACHE_DIR": str(tmp_path / f"cache{len(tables)}"), "SHBENCH_THREADS": threads}
        out = tmp_path / f"run{len(tables)}"
        result = run_cli(["sweep", str(config), "-o", str(out), "--quiet"], env=env)
        assert result.returncode == 0, result.stderr
        tables.append((out / "results.csv").read_bytes())
    assert tables[0] == tables[1] == tables[2]


# ------------------------------------------------------------------ sweep folders and configs
def _tiny_config(tmp_path, **sections) -> Path:
    """TINY_SWEEP with ``sections``' lines appended to their tables (``{"ground_truth": "seed = -1"}``)."""
    text = TINY_SWEEP
    for table, line in sections.items():
        text = text.replace(f"[{table}]\n", f"[{table}]\n{line}\n") if f"[{table}]" in text else \
            text + f"\n[{table}]\n{line}\n"
    path = tmp_path / "tiny.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("sections,message", [
    ({"ground_truth": "seed = -1"}, "ground_truth.seed must be an integer in [0, 32768)"),
    ({"ground_truth": 'variant = "scalar_rgb"'}, "ground_truth.variant must be one of"),
    ({"quadrature": "windows = []"}, "quadrature.windows is empty"),
    ({"mc": "windows = []"}, "mc.windows is empty"),
    ({"mc": "scene_seeds = { shpere = 1 }"}, "mc.scene_seeds names scene 'shpere', which is not among scenes"),
])
def test_sweep_config_errors_leave_the_folder_as_it_was(tmp_path, capsys, sections, message):
    out = tmp_path / "out"
    (out / "points").mkdir(parents=True)
    (out / "points" / "finished.json").write_text("{}")
    (out / "sweep.json").write_text('{"config_hash": "before"}')
    one_line_error(capsys, ["sweep", str(_tiny_config(tmp_path, **sections)), "-o", str(out), "--quiet"], message)
    assert (out / "points" / "finished.json").is_file()
    assert (out / "sweep.json").read_text() == '{"config_hash": "before"}'


def test_variant_option_checked_before_the_folder_is_touched(tmp_path, capsys):
    out = tmp_path / "out"
    one_line_error(capsys, ["sweep", str(_tiny_config(tmp_path)), "-o", str(out), "--variant", "scalar_rgb",
                            "--quiet"], "variant must be one of auto, llvm_ad_rgb, cuda_ad_rgb")
    assert not out.exists()


def test_seed_count_beyond_the_limit(tmp_path, capsys):
    config = tmp_path / "seeds.toml"
    config.write_text(TINY_SWEEP.replace("seeds = 2", "seeds = 100000000000"))
    one_line_error(capsys, ["sweep", str(config), "-o", str(tmp_path / "out")], "seeds must be a count in 1..100000")


def test_output_that_is_a_file(tmp_path, capsys):
    target = tmp_path / "afile"
    target.write_text("keep")
    one_line_error(capsys, ["sweep", str(_tiny_config(tmp_path)), "-o", str(target)], "is a file, not a folder")
    assert target.read_text() == "keep"


def test_an_envmap_without_light_is_refused_by_the_sweep(tmp_path, capsys):
    black = write_exr(tmp_path / "black.exr", np.zeros((8, 16, 3)))
    config = tmp_path / "black.toml"
    config.write_text(TINY_SWEEP.replace('envmaps = ["studio", "sunset"]', f'envmaps = ["{black}"]'))
    one_line_error(capsys, ["sweep", str(config), "-o", str(tmp_path / "out")], "has no light")


def test_image_names_stay_in_the_images_folder():
    """An envmap or scene given as a path names its images without separators (nothing outside images/)."""
    from harness.io_utils import image_stem
    from harness.representations.sweep_points import representation_image_name
    from harness.sweep.plan import Group
    from harness.sweep.rotations import turntable_name
    from harness.sweep.images import gt_image_name, image_name

    group = Group(scene="../scenes/ball.toml", envmap="alt/../../../etc/sky.exr")
    stem = image_stem(group.scene, group.envmap)
    names = [image_name(group, "quadrature", "none", None, None, 2), image_name(group, "mc", "none", "sobol", 100, 2),
             gt_image_name(group, 2, 2), gt_image_name(group, -1, 2), representation_image_name(group, "zh3"),
             turntable_name(group.scene, group.envmap)]
    for name in names:
        assert "/" not in name and "\\" not in name and name.startswith(stem), name
    assert image_stem("sphere", "studio@128x64") == "sphere__studio@128x64"  # plain names unchanged
    assert image_stem("sphere", "synthetic:sky") == "sphere__synthetic:sky"


def test_damaged_part_is_recomputed_on_resume_and_refused_by_report(tmp_path, capsys):
    config = _tiny_config(tmp_path)
    cache = {"SHBENCH_CACHE_DIR": str(tmp_path / "cache")}
    out = tmp_path / "out"
    first = run_cli(["sweep", str(config), "-o", str(out), "--quiet"], env=cache)
    assert first.returncode == 0, first.stderr
    reference = (out / "results.csv").read_bytes()
    part = sorted((out / "parts").glob("*.parquet"))[0]
    part.write_bytes(part.read_bytes()[:100])
    resumed = run_cli(["sweep", str(config), "-o", str(out), "--resume", "--quiet"], env=cache)
    assert resumed.returncode == 0, resumed.stderr
    assert "1 units run, 9 resumed" in resumed.stdout, resumed.stdout  # the damaged unit only
    assert (out / "results.csv").read_bytes() == reference
    (out / "results.parquet").write_bytes(b"junk")
    one_line_error(capsys, ["report", str(out)], "is not a readable Parquet file")


def test_malformed_scheduler_address(tmp_path, capsys):
    pytest.importorskip("distributed")
    one_line_error(capsys, ["sweep", str(_tiny_config(tmp_path)), "-o", str(tmp_path / "out"), "--executor", "dask",
                            "--scheduler", "notaurl"], "is not a Dask address")


def test_summary_of_a_sweep_whose_every_group_failed():
    from harness.report.summary import summary_table

    header, rows = summary_table([], {})
    assert rows == [] and header[:4] == ["scene", "envmap", "reference", "GT noise floor"]


# ------------------------------------------------------------------ found by probing the CLI
def test_output_onto_a_device_or_a_link_is_written_through_not_replaced(tmp_path):
    from harness.io_utils import write_text_atomic

    write_text_atomic(os.devnull, "x")
    assert Path(os.devnull).is_char_device()
    if Path("/dev/full").exists():
        with pytest.raises(UserError, match="No space left"):
            write_text_atomic("/dev/full", "x")
        assert Path("/dev/full").is_char_device()
    target = tmp_path / "target.json"
    target.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(target.name)
    write_text_atomic(link, "new")
    assert link.is_symlink() and target.read_text() == "new"
    with pytest.raises(UserError, match="is a file, not a folder"):
        write_text_atomic(target / "x.json", "y")


def test_few_spp_on_a_large_image_never_renders_a_pass_of_zero_spp(monkeypatch):
    from harness.render import groundtruth

    counts = []
    monkeypatch.setattr(groundtruth, "render_pass", lambda scene, spp, seed: (counts.append(spp) or np.ones((1, 1, 4)), spp))
    groundtruth.render_half(None, 1, 0, 9_000_000)  # 9e6 samples: two passes by the sample limit, but 1 spp
    assert counts == [1]
    counts.clear()
    groundtruth.render_half(None, 4, 0, 9_000_000)  # 5 passes by the limit, at most 4 of 1 spp
    assert counts == [1, 1, 1, 1]
    counts.clear()
    groundtruth.render_half(None, 4, 0, 2_000_000)  # under the limit: one pass
    assert counts == [4]


def test_flip_of_a_black_reference_is_nan_not_an_abort():
    from harness.metrics import flip_masked

    mask = np.ones((8, 8), bool)
    assert np.isnan(flip_masked(np.zeros((8, 8, 3)), np.ones((8, 8, 3)), mask))


def test_negative_mc_seed_and_tiny_rotation_axis():
    from harness.conventions import rotation_matrix
    from harness.envmap import synthetic
    from harness.projection.montecarlo import project_mc

    with pytest.raises(UserError, match="MC seed must be an integer >= 0"):
        project_mc(synthetic.constant(1.0, height=8), 1, "uniform", [10], -1)
    np.testing.assert_allclose(rotation_matrix([1e-300, 0, 0], 90), rotation_matrix([1, 0, 0], 90))


def test_mc_projection_too_large_for_memory_is_refused(monkeypatch):
    from harness.projection import montecarlo

    pages = {"SC_PHYS_PAGES": 6 * 2**20, "SC_PAGE_SIZE": 4096}  # 24 GiB
    monkeypatch.setattr(os, "sysconf", lambda name: pages[name])
    with pytest.raises(UserError, match="needs about .* GiB"):
        montecarlo._check_memory(64, 10**8)
    montecarlo._check_memory(8, 10**8)  # 8 GiB of sums and samples: allowed


def test_ctrl_c_wrapped_by_drjit_is_an_interrupt():
    from harness.cli import _caused_by_interrupt

    try:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as interrupt:
            raise RuntimeError("record(): error encountered while recording a frozen function") from interrupt
    except RuntimeError as error:
        assert _caused_by_interrupt(error)
    assert not _caused_by_interrupt(RuntimeError("a real bug"))


def test_output_into_a_closed_pipe_is_quiet():
    result = subprocess.run(" ".join(SHBENCH + ["project", "city", "--degree", "64"]) + " | head -c 1",
                            shell=True, capture_output=True, text=True, timeout=300,
                            executable="/bin/bash")
    assert "Traceback" not in result.stderr and "BrokenPipe" not in result.stderr, result.stderr


def test_16_bit_grey_png_and_float_tiff_keep_their_values(tmp_path):
    from PIL import Image

    from harness.envmap.io import read_image

    Image.fromarray(np.full((4, 8), 32896, np.uint16)).save(tmp_path / "g16.png")
    Image.fromarray(np.full((4, 8), 128, np.uint8)).save(tmp_path / "g8.png")
    Image.fromarray(np.full((4, 8), 2.5, np.float32)).save(tmp_path / "f.tif")
    np.testing.assert_allclose(read_image(tmp_path / "g16.png"), read_image(tmp_path / "g8.png"), rtol=1e-6)
    np.testing.assert_array_equal(read_image(tmp_path / "f.tif"), np.full((4, 8, 3), 2.5, np.float32))


def test_gate_coefficients_whose_stated_degree_disagrees(tmp_path, capsys):
    import json

    out = tmp_path / "c.json"
    assert main(["project", "city", "--degree", "2", "-o", str(out)]) == 0
    doc = json.loads(out.read_text())
    doc["degree"] = 1  # 9 coefficients stated as degree 1 (4)
    out.write_text(json.dumps(doc))
    capsys.readouterr()
    one_line_error(capsys, ["gate", "--coefficients", str(out), "-o", str(tmp_path / "g")],
                   "states degree 1 but holds 9 coefficients")


def test_image_degrees_outside_the_degrees_warn():
    from harness.sweep.config import SweepConfig

    with pytest.warns(UserWarning, match="report.image_degrees 12 not among degrees"):
        config = SweepConfig(name="x", envmaps=("studio",), scenes=("sphere",), degrees=(0, 1, 2),
                             image_degrees=(1, 12))
    assert config.image_degrees == (1,)
