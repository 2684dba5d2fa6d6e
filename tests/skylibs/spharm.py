"""Runs skylibs' own SH code on a latlong array written by tests/test_skylibs.py (in skylibs' own venv).

    python tests/skylibs/spharm.py BITMAP.npy MAX_L  -> JSON {"coeffs": (C, 2, L+1, L+1), "skylibs": version}

``tools3d.spharm.SphericalHarmonic(array, max_l=L)`` wraps the array as a ``LatLong``
EnvironmentMap and expands each channel with pyshtools' ``SHExpandDH(norm=4, sampling=2)``.
"""
import json
import sys
from importlib.metadata import version

import numpy as np
from tools3d.spharm import SphericalHarmonic

data = np.load(sys.argv[1]).astype(np.float64)
sh = SphericalHarmonic(data, max_l=int(sys.argv[2]))
print(json.dumps({"coeffs": np.asarray(sh.coeffs).tolist(), "skylibs": version("skylibs"),
                  "pyshtools": version("pyshtools")}))
