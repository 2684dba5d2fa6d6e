"""shbench: a Mitsuba-validated benchmark harness for spherical-harmonics lighting.

Stages (one module or sub-package each, data flowing one way):
``envmap`` -> ``projection`` -> ``sh`` (basis, convolution, fused evaluation)
-> ``scene`` / ``render`` (ground truth, G-buffer, SH render) -> ``metrics``
-> ``sweep`` -> ``report`` / ``gate``. Frames and SH phase live in
``conventions``.
"""

__version__ = "0.1.0"
