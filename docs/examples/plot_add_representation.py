"""
Add a representation
====================

*Would my own probe format beat SH at the same storage?*

A lighting representation is a plugin: a :class:`harness.representations.Representation`
subclass with its storage (``floats_per_channel``), its citation, a fit from radiance SH
coefficients and a Dr.Jit evaluation of irradiance, registered by name with
:func:`harness.representations.register_representation`. Once registered it is measured like
the bundled ones: here with :func:`harness.representations.sphere_metric.sphere_errors`
(irradiance over the sphere against the exact irradiance), and it is accepted by a sweep's
``representations`` key too.
"""

import math

import matplotlib.pyplot as plt
import numpy as np

from harness.envmap import load_environment
from harness.representations import Encoding, Representation, register_representation
from harness.representations.sphere_metric import sphere_errors


class Ambient(Representation):
    """One constant per channel: the mean irradiance (the ambient term of old engines)."""

    floats_per_channel = 1
    citation = "the constant ambient term"
    family = "ambient"

    def fit_coefficients(self, coefficients):
        # E is constant when only band 0 is kept: E = Ahat_0 L_00 Y_00 = pi L_00 / (2 sqrt(pi)).
        return Encoding(self.name, coefficients[:1] * (math.pi * 0.5 / math.sqrt(math.pi)))

    def irradiance_dr(self, encoding, normals):
        import drjit as dr

        # the floats travel as a Dr.Jit array (gathered), never as literals: no recompilation per map
        from harness.representations._common import float_buffer, gather

        buffer = float_buffer(encoding.values.reshape(3))
        return [gather(buffer, ch) + 0.0 * normals.x for ch in range(3)]


register_representation("ambient-constant", Ambient)

env = load_environment("sunset")
names = ["ambient-constant", "sh-l1", "zh3", "sh-l2"]
results = sphere_errors(env, names, points=4096)
for r in results:
    print(f"{r.representation:18s} {r.floats_per_channel:3d} floats/channel  rel. RMS {100 * r.rel_rmse:6.2f} %")

plt.figure(figsize=(5, 3.5))
plt.semilogy([r.floats_per_channel for r in results], [r.rel_rmse for r in results], "o")
for r in results:
    plt.annotate(r.representation, (r.floats_per_channel, r.rel_rmse), textcoords="offset points", xytext=(4, 4))
plt.xlabel("floats per channel")
plt.ylabel("relative RMS irradiance error (sunset)")
plt.tight_layout()
