"""
Judge an engine's probe
=======================

*My engine stores SH in its own convention. Are its numbers what they should be?*

Each engine format (:mod:`harness.engines`) knows its engine's frame, basis signs, constants and
file form. Here we write the exact projection in three.js's own form, read it back as the engine
would hand it over, and convert it to our convention; then we make the classic mistake of
reading three.js numbers as if they were ours, and let the gate's diagnosis
(:func:`harness.gate.external.diagnose`, the one ``shbench gate --coefficients`` prints) name
it. ``shbench gate --coefficients FILE --convention three.js --envmap studio`` runs the whole
check, against Mitsuba renders.
"""

import numpy as np

from harness.engines import get_format
from harness.envmap import load_environment
from harness.gate.external import diagnose, to_ours
from harness.projection import project

env = load_environment("studio")
exact = project(env, 2).values  # ours: (9, 3)

three = get_format("three.js")
text = three.write(exact, three.default_variant, "studio")  # what three.js's sh.toArray() holds
print(text[:160], "...")
parsed = three.read(text, "probe.json")
engine_numbers = np.asarray(parsed.values)
back = to_ours(engine_numbers, "three.js")
print("round trip, max |difference|:", float(np.max(np.abs(back - exact))))

# %%
# three.js's frame is ours rotated by +90 degrees about +Y, so its raw numbers read as ours are
# wrong. The diagnosis tries the known mistakes and names the repairs that explain the numbers.
wrong = engine_numbers
print("relative error read as ours:", float(np.linalg.norm(wrong - exact) / np.linalg.norm(exact)))
for repair, mistake, distance in diagnose(wrong, exact, raw=wrong, convention="ours")[:3]:
    print(f"repair {repair!r} (mistake: {mistake}): remaining distance {distance:.2g}")
