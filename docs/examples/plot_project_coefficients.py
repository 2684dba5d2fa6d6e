"""
Project a map and plot its coefficients
=======================================

*What are the SH coefficients of this environment map, and how is its energy spread over the
bands?*

:func:`harness.projection.project` integrates Mitsuba's bilinear radiance function exactly
against every real SH basis function (``method="quadrature"``). The coefficients are radiance
coefficients L_lm in the basis of :mod:`harness.conventions` (no Condon-Shortley phase, polar
axis +Z of Mitsuba's world frame, flat index l(l+1)+m), shape ((L+1)^2, 3) for RGB.
"""

import matplotlib.pyplot as plt
import numpy as np

from harness.envmap import load_environment
from harness.projection import project

env = load_environment("studio")  # a bundled CC0 HDRI, 1024 x 512
degree = 8
c = project(env, degree)
print(c.values.shape, "coefficients (K, RGB)")

# %%
# The power per band, sum over m of L_lm^2 (Rec.709 luminance weights on the channels), and
# the band-0..2 coefficients themselves: the nine numbers of Ramamoorthi and Hanrahan.
lum = c.values @ np.array([0.2126, 0.7152, 0.0722])
power = [np.sum(lum[l * l:(l + 1) ** 2] ** 2) for l in range(degree + 1)]

fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(9, 3.5))
ax0.semilogy(range(degree + 1), power, "o-")
ax0.set(xlabel="degree l", ylabel="band power (luminance)", title="studio")
ax1.bar(range(9), lum[:9])
ax1.set_xticks(range(9), [f"{l},{m}" for l in range(3) for m in range(-l, l + 1)], rotation=45)
ax1.set(xlabel="(l, m)", ylabel="L_lm (luminance)", title="the first nine coefficients")
fig.tight_layout()
