"""
Project a map and plot its coefficients
=======================================

*What are the SH coefficients of this environment map, band by band?*
"""
import matplotlib.pyplot as plt
import numpy as np

from harness.envmap import load_environment
from harness.projection import project

env = load_environment("studio")
c = project(env, 8)
print(c.values.shape)
power = [np.sum(c.values[l * l:(l + 1) ** 2] ** 2) for l in range(9)]
plt.semilogy(power, "o-")
plt.xlabel("degree l")
plt.ylabel("band power")
