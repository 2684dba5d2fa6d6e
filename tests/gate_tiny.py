"""A tiny gate configuration for the tests: one 24 x 24 sphere under a 64 x 32 map, seconds a run.

The accuracy and exact-reference limits are derived from a clean run exactly
as configs/gate.toml's are (:func:`harness.gate.derive.accuracy_limit`,
:func:`~harness.gate.derive.exact_limit`), so every test judges against
limits made the documented way.
"""

from __future__ import annotations

import textwrap
from pathlib import Path


def _header(name: str) -> str:
    """The gate configs' name, false-alarm rate and [ground_truth] table (one 24 x 24 GT at 1024 spp)."""
    return textwrap.dedent(f"""\
        name = "{name}"
        false_alarm_rate = 0.001

        [ground_truth]
        spp = 1024
        resolution = 24
        subpixel = 2
        variant = "llvm_ad_rgb"

        """)


TINY_TOML = _header("tiny") + textwrap.dedent("""\
    [validation]
    cases = [{{ scene = "sphere", envmap = "city@64x32" }}]

    [accuracy]
    scenes = ["sphere"]
    envmaps = ["city@64x32"]
    degrees = [1, 2]
    max_degree = 2

    [accuracy.limits.sphere]
    "city@64x32" = {{ 1 = {l1}, 2 = {l2} }}

    [exact]
    scenes = ["sphere"]
    envmaps = ["city@64x32"]
    degrees = [1, 2, 4]
    max_degree = 4

    [exact.limits.sphere]
    "city@64x32" = {{ 1 = {x1}, 2 = {x2}, 4 = {x4} }}

    [curves]
    monotone_scenes = ["sphere"]
    mc_envmaps = ["synthetic:gradient-sky"]
    mc_degree = 2
    mc_seeds = 16
    uniform_samples = [100, 1000, 10000]
    samplers = ["stratified"]
    sampler_samples = 1000

    [regression]
    enabled = {regression}
    baseline = "baseline.json"

    [byo]
    scenes = ["sphere"]
    allowance = 0.02
    """)


def write_tiny(folder: Path, *, l1: float = 1.0, l2: float = 1.0, regression: bool = True, extra: str = "",
               exact=(1.0, 1.0, 1.0)) -> Path:
    path = Path(folder) / "tiny.toml"
    x1, x2, x4 = exact
    path.write_text(TINY_TOML.format(l1=l1, l2=l2, x1=x1, x2=x2, x4=x4, regression=str(regression).lower()) + extra)
    return path


def make_tiny(folder: Path) -> Path:
    """A tiny config with derived accuracy limits and a baseline beside it; returns the config path."""
    from harness.gate import load_config, run_gate
    from harness.gate.derive import accuracy_limit, exact_limit

    clean = run_gate(load_config(write_tiny(folder, regression=False)))
    (q,) = clean.measurements.quadrature
    (x,) = clean.measurements.exact
    path = write_tiny(folder, l1=accuracy_limit(q.errors[1]), l2=accuracy_limit(q.errors[2]),
                      exact=tuple(exact_limit(x.errors[d], x.accuracy) for d in (1, 2, 4)))
    result = run_gate(load_config(path), update_baseline=True)
    assert result.exit_code == 0, result.table()
    return path


GLOSSY_TOML = _header("tiny-glossy") + textwrap.dedent("""\
    [glossy]
    scenes = ["sphere"]
    envmaps = ["city@64x32", "synthetic:constant"]
    materials = ["ggx:0.1", "ggx:0.3", "ggx:0.7"]
    degrees = [2, 4]
    max_degree = 4
    resolved_fraction = 0.1

    [regression]
    enabled = false
    """)


def make_tiny_glossy(folder: Path) -> Path:
    """A tiny ``[glossy]``-only config (24 x 24 sphere, three alphas, a 64 x 32 map and the white furnace)
    with limits derived from a clean run as configs/gate.toml's are; returns the config path."""
    from harness.gate import load_config, run_gate
    from harness.gate.derive import limits_toml

    path = Path(folder) / "tiny-glossy.toml"
    tables = []
    for material in ("ggx:0.1", "ggx:0.3", "ggx:0.7"):
        tables.append(f'[glossy.limits."sphere/{material}"]\n"city@64x32" = {{ 2 = 1.0, 4 = 1.0 }}\n'
                      '"synthetic:constant" = { 2 = 1.0, 4 = 1.0 }\n')
    path.write_text(GLOSSY_TOML + "\n" + "\n".join(tables))
    clean = run_gate(load_config(path))
    assert clean.exit_code == 0, clean.table()
    config = load_config(path)
    path.write_text(GLOSSY_TOML + "\n" + limits_toml(config, clean.measurements))
    return path
