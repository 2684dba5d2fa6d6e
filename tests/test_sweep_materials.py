"""The sweep's material axis: [materials] keys, the plan of glossy groups, and a small glossy sweep end to end."""

import math

import pytest

from harness.errors import UserError
from harness.sweep import SweepConfig, from_dict, run_sweep
from harness.sweep.plan import count_points, iter_points, plan
from harness.sweep.results import IDENTITY, read_csv

BASE = dict(envmaps=("studio",), scenes=("sphere",), degrees=(0, 2), samplers=(), windows=("none",))


def test_material_names_are_canonical_and_checked():
    c = SweepConfig(**BASE, material_names=("roughness:0.5", "mirror"), material_scenes=("sphere",),
                    material_scene_names={"pokeball": ["plastic:0.2"]})
    assert c.material_pairs == (("sphere", "ggx:0.25"), ("sphere", "mirror"), ("pokeball", "plastic:0.2"))
    assert c.materials == ("diffuse", "ggx:0.25", "mirror", "plastic:0.2")
    assert c.all_scenes == ("sphere", "pokeball")
    with pytest.raises(UserError, match="diffuse points are the rest of the sweep"):
        SweepConfig(**BASE, material_names=("diffuse",), material_scenes=("sphere",))
    with pytest.raises(UserError, match="materials.scenes is empty"):
        SweepConfig(**BASE, material_names=("ggx:0.1",))
    with pytest.raises(UserError, match="unknown materials.method"):
        SweepConfig(**BASE, material_names=("ggx:0.1",), material_scenes=("sphere",), glossy_methods=("phong",))
    with pytest.raises(UserError, match="materials.degrees must be among degrees"):
        SweepConfig(**BASE, material_names=("ggx:0.1",), material_scenes=("sphere",), material_degrees=(4,))
    with pytest.raises(UserError, match="materials.resolution"):
        SweepConfig(**BASE, material_names=("ggx:0.1",), material_scenes=("sphere",), material_resolution=-1)
    with pytest.raises(UserError, match="ggx:ALPHA"):
        SweepConfig(**BASE, material_names=("ggx:7",), material_scenes=("sphere",))


def test_toml_table_and_unknown_keys():
    doc = {"envmaps": ["studio"], "scenes": ["sphere"], "degrees": [0, 2], "mc": {"samplers": []},
           "materials": {"names": ["ggx:0.1"], "scenes": ["sphere"], "scene_names": {"pokeball": ["plastic:0.2"]},
                         "degrees": [2], "resolution": 16, "methods": ["zonal", "sh-exact-brdf"]}}
    c = from_dict(doc)
    assert c.material_resolution == 16 and c.glossy_degrees == (2,) and c.glossy_methods == ("zonal", "sh-exact-brdf")
    assert c.resolution_of("ggx:0.1") == 16 and c.resolution_of("diffuse") == c.ground_truth.resolution
    with pytest.raises(UserError, match="unknown key materials.'alpha'"):
        from_dict({**doc, "materials": {"alpha": 0.1}})
    with pytest.raises(UserError, match="scene_names must be a table"):
        from_dict({**doc, "materials": {"names": ["ggx:0.1"], "scenes": ["sphere"], "scene_names": ["x"]}})


def test_configs_without_materials_keep_their_hash():
    assert SweepConfig(**BASE).config_hash() == SweepConfig(**BASE, glossy_methods=("zonal",)).config_hash()
    assert SweepConfig(**BASE).config_hash() != SweepConfig(**BASE, material_names=("ggx:0.1",),
                                                             material_scenes=("sphere",)).config_hash()


def test_plan_of_material_groups():
    c = SweepConfig(**BASE, material_names=("ggx:0.3", "mirror"), material_scenes=("sphere",),
                    material_scene_names={"pokeball": ["plastic:0.2"]})
    units = plan(c)
    glossy = [u for u in units if u.group.material != "diffuse"]
    by_material = {}
    for u in glossy:
        by_material.setdefault(u.group.material, []).append(u.glossy_method)
    assert by_material == {"ggx:0.3": ["zonal", "zonal-frostbite", "zonal-filament", "split-sum", "sh-exact-brdf"],
                           "mirror": ["sh-exact-brdf"], "plastic:0.2": ["sh-exact-brdf"]}
    assert len({u.unit_id for u in units}) == len(units)  # material and method are part of the id
    points = list(iter_points(c))
    assert count_points(c) == (len(units), len(points))
    split = [p for p in points if p[-1] == "split-sum"]
    assert len(split) == 1 and split[0][8] is None  # one point a group, no degree
    assert len(IDENTITY) == len(points[0])
    assert c.subpixel_of("mirror") >= 4 and c.subpixel_of("ggx:0.3") == c.ground_truth.subpixel


@pytest.fixture(scope="module")
def glossy_sweep(tmp_path_factory):
    config = SweepConfig(name="glossy-test", envmaps=("studio",), scenes=("sphere",), degrees=(0, 2, 4),
                         samplers=(), windows=("none",), image_degrees=(2,), perceptual="none",
                         ground_truth=dict_gt(), material_names=("ggx:0.3", "mirror"), material_scenes=("sphere",),
                         material_scene_names={"pokeball": ["plastic:0.2"]}, material_resolution=24)
    out = tmp_path_factory.mktemp("glossy")
    return run_sweep(config, out, progress=False), config


def dict_gt():
    from harness.sweep import GroundTruthConfig

    return GroundTruthConfig(spp=256, resolution=24)


def test_glossy_sweep_rows(glossy_sweep):
    result, config = glossy_sweep
    assert not result.failures
    rows = read_csv(result.output / "results.csv")
    glossy = [r for r in rows if r["material"] != "diffuse"]
    assert {r["material"] for r in glossy} == {"ggx:0.3", "mirror", "plastic:0.2"}
    assert all(r["glossy_method"] is None for r in rows if r["material"] == "diffuse")
    for r in glossy:
        assert r["reference"] == "exact" and r["rel_rmse"] is not None and math.isfinite(r["rel_rmse"])
        if r["glossy_method"] == "split-sum":
            assert r["degree"] is None
        else:
            assert r["degree"] in config.glossy_degrees
        zonal = r["glossy_method"].startswith("zonal")
        assert (r["rel_rmse_vs_sh_exact"] is not None) == zonal
    exact = sorted((r for r in glossy if r["material"] == "ggx:0.3" and r["glossy_method"] == "sh-exact-brdf"),
                   key=lambda r: r["degree"])
    assert exact[0]["rel_rmse"] > exact[-1]["rel_rmse"]  # more bands, less truncation error


def test_glossy_references_agree_with_mitsuba(glossy_sweep):
    """Every group's reference against its Mitsuba render: the Poke ball's textured plastic included."""
    import json

    result, _ = glossy_sweep
    groups = json.loads((result.output / "results.json").read_text())["groups"]
    for label, group in groups.items():
        z = group["reference"]["z_vs_mitsuba"]
        assert z is not None and abs(z) < 4.0, (label, z)


def test_refine_stage_recomputes_a_glossy_reference_that_leaves_points_unresolved():
    """A reference stating 1.0 resolves nothing: the refine stage asks for smallest error / (1.05 x 3)."""
    from dataclasses import replace

    from harness.metrics import RESOLVED_Z
    from harness.sweep.context import prepare_group
    from harness.sweep.plan import plan as plan_units
    from harness.sweep.refine import refine_glossy_reference

    config = SweepConfig(name="refine-test", envmaps=("studio",), scenes=("sphere",), degrees=(0, 2, 4),
                         samplers=(), windows=("none",), perceptual="none", ground_truth=dict_gt(),
                         material_names=("ggx:0.5",), material_scenes=("sphere",), material_resolution=16)
    group = next(u.group for u in plan_units(config) if u.group.material == "ggx:0.5")
    ctx = prepare_group(group, config)
    first = ctx.reference.accuracy
    assert 0 < first < 1e-3
    refine_glossy_reference(ctx, config)  # the first reference resolves its points: nothing to do
    assert ctx.reference_info["progressive"]["refined"] is False and ctx.reference.accuracy == first
    ctx.reference = replace(ctx.reference, accuracy=1.0)
    refine_glossy_reference(ctx, config)
    record = ctx.reference_info["progressive"]
    assert record["refined"] is True and record["accuracy"] == 1.0
    assert math.isclose(record["target"], record["smallest_error"] / (1.05 * RESOLVED_Z))
    assert ctx.reference.accuracy == record["refined_accuracy"] < 1.0
    assert ctx.noise["gt_noise_rel_rmse"] == ctx.reference.accuracy
