"""
Error against degree for your own HDRI
======================================

*How many SH bands does my environment map need for diffuse lighting?*

Any equirectangular EXR, Radiance ``.hdr`` or LDR image (2:1) loads by path with
:func:`harness.envmap.load_environment`. Here we write a small HDRI of our own (a sky gradient
with a bright sun disc) to a temporary EXR, load it back, and measure the relative RMS error of
the SH irradiance over the sphere at each degree against the exact irradiance (degree 64), as
``shbench representations`` does, without a scene or a path tracer.
"""

import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from harness.envmap import load_environment
from harness.envmap.synthetic import gradient_sky, sun_disc
from harness.projection import project
from harness.sh import clamped_cosine_per_coefficient, sh_basis, truncation_bound
from harness.sh.windows import fibonacci_sphere

# %%
# A map of our own, written as an EXR (OpenEXR is a dependency of shbench).
import OpenEXR

pixels = gradient_sky(height=128).bitmap + sun_disc(height=128, sun_radiance=200.0).bitmap
path = Path(tempfile.mkdtemp()) / "my-sky.exr"
OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION}, {"RGB": pixels.astype(np.float32)}).write(str(path))
env = load_environment(path)
print(env.bitmap.shape, env.name)

# %%
# The exact irradiance needs high degrees only for the reference: the clamped cosine's
# coefficients Ahat_l fall as l^-5/2, so degree 32 is far below every error shown here.
# E(n) = sum_lm Ahat_l L_lm Y_lm(n), evaluated with the basis in numpy (float64).
normals = fibonacci_sphere(4096)
reference_degree = 32
basis = sh_basis(normals, reference_degree)  # (N, (L+1)^2)
c = project(env, reference_degree).values * clamped_cosine_per_coefficient(reference_degree)[:, None]


def irradiance_to(degree):
    k = (degree + 1) ** 2
    return basis[:, :k] @ c[:k]


reference = irradiance_to(reference_degree)
degrees = list(range(0, 9))
errors = [np.sqrt(np.mean((irradiance_to(d) - reference) ** 2) / np.mean(reference ** 2)) for d in degrees]
print([f"{e:.2e}" for e in errors])

plt.figure(figsize=(5, 3.5))
plt.semilogy(degrees, errors, "o-", label="SH irradiance")
plt.semilogy(degrees, [truncation_bound(d) for d in degrees], "--", label="R&H truncation bound (white-noise light)")
plt.xlabel("SH degree L")
plt.ylabel("relative RMS irradiance error")
plt.legend()
plt.tight_layout()
