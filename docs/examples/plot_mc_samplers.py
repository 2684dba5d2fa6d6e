"""
Monte Carlo samplers against N
==============================

*How many samples does a Monte Carlo projection need, and which sampler should I use?*

The seed paper projects with uniform random directions. :func:`harness.projection.project`
offers four unbiased samplers (``uniform``, ``stratified``, ``sobol``, ``importance``); their
coefficients are compared here with the exact quadrature of the same map, the error a sweep
records as ``coeff_rel_error``, over a few seeds.
"""

import matplotlib.pyplot as plt
import numpy as np

from harness.envmap import load_environment
from harness.projection import SAMPLERS, project

env = load_environment("synthetic:sun-disc")  # a small sun on a sky: hard for uniform sampling
degree = 2
exact = project(env, degree).values
counts = [100, 1000, 10_000]
seeds = range(3)

plt.figure(figsize=(5, 3.5))
for sampler in SAMPLERS:
    errors = [np.median([np.linalg.norm(project(env, degree, method="mc", sampler=sampler, n_samples=n,
                                                seed=s).values - exact) / np.linalg.norm(exact)
                         for s in seeds]) for n in counts]
    plt.loglog(counts, errors, "o-", label=sampler)
plt.loglog(counts, [errors[0] * (n / counts[0]) ** -0.5 for n in counts], "k:", label="N^-1/2")
plt.xlabel("samples N")
plt.ylabel("coefficient error (median of 3 seeds)")
plt.legend()
plt.tight_layout()
