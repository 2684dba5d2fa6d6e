"""
Load a sweep's results into pandas
==================================

*I ran a sweep; how do I analyse its numbers myself?*

:func:`harness.sweep.run_sweep` writes a results folder (``results.csv``, ``results.parquet``,
``results.json``, images, a report); :func:`harness.sweep.load_results` reads it back as a typed
pandas DataFrame whose ``attrs`` hold ``results.json`` (provenance, noise floors, timings). Here a
tiny sweep (one map, the sphere, degrees 0-2, 16^2 renders at 16 spp) runs into a temporary
folder.
"""

import tempfile

import matplotlib.pyplot as plt

from harness.sweep import GroundTruthConfig, SweepConfig, load_results, run_sweep

config = SweepConfig(name="tiny", envmaps=("studio",), scenes=("sphere",), degrees=(0, 1, 2),
                     samplers=("uniform",), samples=(100, 1000), seeds=(0, 1), image_degrees=(2,),
                     perceptual="none", ground_truth=GroundTruthConfig(spp=16, resolution=16))
folder = tempfile.mkdtemp()
run_sweep(config, folder, progress=False, write_report=False)
df = load_results(folder)
print(df.shape)
print(df[["method", "sampler", "n_samples", "seed", "degree", "reference", "rel_rmse_debiased",
          "resolved"]].head(8).to_string())

# %%
# The headline error against degree, quadrature against MC (median over seeds).
q = df[df.method == "quadrature"].groupby("degree").rel_rmse_debiased.median()
mc = df[df.method == "mc"].groupby(["n_samples", "degree"]).rel_rmse_debiased.median().unstack(0)
plt.figure(figsize=(5, 3.5))
plt.semilogy(q.index, q.values, "o-", label="quadrature")
for n in mc.columns:
    plt.semilogy(mc.index, mc[n].values, "s--", label=f"MC uniform, N = {n}")
plt.xlabel("SH degree L")
plt.ylabel("rel_rmse_debiased")
plt.legend()
plt.tight_layout()
