"""shbench: a Mitsuba-validated benchmark harness for spherical-harmonics lighting.

Stages (one module or sub-package each, data flowing one way):
``envmap`` -> ``projection`` -> ``sh`` (basis, convolution, fused evaluation)
-> ``scene`` / ``render`` (ground truth, G-buffer, SH render) -> ``metrics``
-> ``sweep`` -> ``report`` / ``gate``. Frames and SH phase live in
``conventions``.
"""

# The one source of the version: pyproject.toml reads this line without importing the package
# ([tool.setuptools.dynamic]); `shbench --version` and every results/gate/bench provenance read it too.
__version__ = "0.2.0"

from .backend import pin_blas_to_one_thread as _pin_blas_to_one_thread

_pin_blas_to_one_thread()  # the same bits on any thread setting (see the function)
