# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.7
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 04 The strategy against a naive plan
#
# The paper's evidence (section 5) is a comparison: the same part digitized
# with and without the placement strategy, each cloud evaluated by the
# distance of its points to the NURBS model. Its two parts gave
#
# | part | without | with | ratio |
# |---|---|---|---|
# | flat surfaces with occluded faces (Figure 11) | 0.073 mm | 0.048 mm | 0.66 |
# | complex surfaces (Figure 12) | 0.153 mm | 0.100 mm | 0.65 |
#
# `scanplan.compare` repeats the experiment in simulation: it plans the part
# with the strategy and with a naive plan (axis-aligned views at mid
# stand-off, raster passes; `scanplan.naive_plan`), orders both for execution,
# synthesizes their scans with the sensor's noise model, keeps each
# trajectory's points on the surface it was planned for, and measures the
# distances to the exact trimmed model. The part is the bundled
# `sunglasses_lens.igs`, a small freeform part (9 faces).

# %%
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import scanplan

PARTS = Path("..", "data", "parts")
part = scanplan.load_part(PARTS / "sunglasses_lens.igs")
sensor = scanplan.load_sensor("nrcc")
print(f"{part.path}: {len(part.faces)} faces, {part.area_mm2:.0f} mm^2 (file unit {part.unit_name})")

# %%
result = scanplan.compare(part, sensor, seed=0)

# %% [markdown]
# ## The table

# %%
a, b = result.strategy.summary(), result.baseline.summary()
um = lambda x: "-" if x is None else f"{1000 * x:.3f} um"  # noqa: E731
rows = [
    ("mean distance to CAD", um(b["mean_mm"]), um(a["mean_mm"])),
    ("RMS distance", um(b["rms_mm"]), um(a["rms_mm"])),
    ("95th percentile", um(b["p95_mm"]), um(a["p95_mm"])),
    ("coverage of the area", f"{100 * b['coverage']:.1f} %", f"{100 * a['coverage']:.1f} %"),
    ("viewpoints", str(b["viewpoints"]), str(a["viewpoints"])),
    ("trajectories", str(b["trajectories"]), str(a["trajectories"])),
    ("points kept", str(b["points_kept"]), str(a["points_kept"])),
    ("scan time, execution order", f"{b['scan_time_s']:.0f} s", f"{a['scan_time_s']:.0f} s"),
    ("scan time, file order", f"{b['file_order_scan_time_s']:.0f} s", f"{a['file_order_scan_time_s']:.0f} s"),
]
print(f"{'':<28} {'without (naive)':>16} {'with (strategy)':>16}")
for name, without, with_ in rows:
    print(f"{name:<28} {without:>16} {with_:>16}")
print(f"\nratio of mean distances, with / without: {result.ratio:.3f}")
print(f"the paper's ratios: {0.048 / 0.073:.3f} (flat part), {0.100 / 0.153:.3f} (complex part)")

# %% [markdown]
# The paper left the order of the viewpoints open (its section 6). Both plans
# are carried out in the order `scanplan.order_plan` computes; the last two
# rows give the scan time in that order and in the order of the plan file.

# %% [markdown]
# ## Where the difference comes from
#
# In simulation the only error is the sensor's modelled noise, so the
# distances follow the geometry each plan measures with. The range and the
# two incidence angles of the kept points of both plans:

# %%
fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
for outcome, name in ((result.baseline, "without (naive)"), (result.strategy, "with (strategy)")):
    sim, kept = outcome.simulation, outcome.kept
    for ax, values, label in zip(axes, (sim.d_mm[kept], np.abs(sim.alpha_deg[kept]), np.abs(sim.beta_deg[kept])),
                                 ("range d (mm)", "|alpha| (deg)", "|beta| (deg)")):
        ax.hist(values, bins=50, density=True, histtype="step", linewidth=1.5, label=name)
        ax.set_xlabel(label)
axes[0].axvspan(sensor.standoff_min_mm, sensor.standoff_max_mm, color="tab:green", alpha=0.08)
axes[0].set_ylabel("density of kept points")
axes[0].legend()
fig.suptitle("Measuring geometry of the kept points")
plt.show()

# %%
for outcome, name in ((result.baseline, "without"), (result.strategy, "with")):
    sim, kept = outcome.simulation, outcome.kept
    print(f"{name:<8} median d {np.median(sim.d_mm[kept]):6.1f} mm   "
          f"median |alpha| {np.median(np.abs(sim.alpha_deg[kept])):5.1f} deg   "
          f"median |beta| {np.median(np.abs(sim.beta_deg[kept])):5.1f} deg   "
          f"median modelled sigma {1000 * np.median(sim.cloud.sigma_mm[kept]):.3f} um")

# %% [markdown]
# The strategy measures close to the best stand-off and near the normal; the
# naive plan's fixed axis views stand farther off and meet the curved lens at
# large angles, up to the 35 degree limit. The simulation keeps only points
# within the depth of field and the incidence limits, so the naive plan's
# lower coverage is the area its axis views do not measure within them.
#
# ## The per-surface selection (Figure 13)
#
# A scan also catches points of faces other than the one it was planned for,
# often at grazing incidence. Since every viewpoint's pose is known, the
# comparison keeps only each trajectory's points on its own face. Evaluating
# the strategy's whole cloud instead:

# %%
everything = scanplan.evaluate(result.strategy.simulation.cloud, part)
print(f"all {everything.n_points} points:   mean distance {um(everything.overall.mean_mm)}")
print(f"{a['points_kept']} kept points: mean distance {um(a['mean_mm'])}")

# %% [markdown]
# The points of other faces raise the mean distance: the selection is part
# of what the strategy gains.
#
# Where the strategy's trajectories overlap (parallel passes, and the
# polishing stations laid where a cell was measured well above the best any
# pose could do), a patch is measured more than once. The comparison keeps, in
# each 0.5 mm cell, the points of the trajectory whose modelled sigma there is
# least (`scanplan.evaluation.best_view_points`; the sigma comes from the
# poses and the CAD, not from the noise drawn). The naive plan keeps all its
# points, as an operator would; thinned the same way it would give:

# %%
print(f"without, thinned alike: {um(result.to_json()['baseline_best_views']['mean_mm'])}"
      f" (all its points: {um(b['mean_mm'])})")

# %% [markdown]
# ## The accuracy floor
#
# For every point of the part, the least expected distance any free sight line
# can give it, whatever the pose (`formulations/accuracy_floor.md`). Read per
# unit area, it shows how close each plan comes to what the sensor model allows,
# and the least ratio any plan measuring the strategy's area could reach:

# %%
floor = result.against_floor()
for name in ("baseline", "strategy"):
    f = floor[name]
    print(f"{name:<8} per unit area {um(f['area_mean_mm'])}, floor under it {um(f['floor_mm'])}")
print(f"least ratio any plan could reach: {floor['ratio_floor']:.3f}")

# %% [markdown]
# ## The model behind the numbers
#
# With Gaussian noise of sigma `s` along a beam meeting the surface at an angle
# `i` to its normal, the expected distance to the surface is
# `s * sqrt(2 / pi) * cos(i)`. From each kept point's modelled sigma and its
# incidence (beam from `sensor_mm`, normal from the simulation):

# %%
for outcome, name in ((result.baseline, "without"), (result.strategy, "with")):
    sim, kept = outcome.simulation, outcome.kept
    beam = sim.cloud.points_mm[kept] - sim.cloud.sensor_mm[kept]
    beam /= np.linalg.norm(beam, axis=1, keepdims=True)
    cos_i = np.abs(np.sum(beam * sim.normals[kept], axis=1))
    expected = np.mean(sim.cloud.sigma_mm[kept] * np.sqrt(2 / np.pi) * cos_i)
    print(f"{name:<8} expected mean distance {um(expected)}, evaluated {um(outcome.evaluation.overall.mean_mm)}")

# %% [markdown]
# The evaluated distances agree with what the variance model predicts, which
# says two things. The simulation and the evaluation add no error of their own
# at this scale; and the simulated distances are a few micrometres, where the paper
# measured 48 to 153 um on a real sensor, distances that hold every error of a
# real acquisition (calibration, the part's registration), not only the
# dispersion the variance model describes. So the ratio here is bounded by
# the spread of the model itself: sigma ranges only from 3.26 um at the best
# geometry to 7.57 um at the worst admissible one (notebook 01), and the ratio
# measures how much of that spread the naive plan wastes, not a real
# sensor's total error.
