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
# # 01 The sensor's accuracy model
#
# Every decision the planner takes rests on one model: the variance of a range
# measurement along the laser beam, as a function of the stand-off `d` and of
# the two incidence angles, `alpha` in the plane of the laser sweep and `beta`
# across it (Prieto et al. 1999, section 3.2, Figures 2 to 4):
#
#     Var = Var(d) + Var(alpha) + Var(beta)
#     Var(d)     = a2 d^2 + a1 d + a0
#     Var(alpha) = c_alpha exp(k_alpha |alpha|)
#     Var(beta)  = c_beta  exp(k_beta  |beta|)
#
# (equation 8 of `formulations/viewpoint_nlp.md`). This notebook plots the
# modelled sigma of the bundled NRCC sensor over its admissible geometry
# (170 mm <= d <= 240 mm, |alpha|, |beta| <= 35 degrees), finds its floor, and
# checks the paper's remark that 8 degrees of incidence cost about as much as
# the whole depth of field.

# %%
import matplotlib.pyplot as plt
import numpy as np

import scanplan

sensor = scanplan.load_sensor("nrcc")
print(sensor.description)
print(f"depth of field  {sensor.standoff_min_mm:g} .. {sensor.standoff_max_mm:g} mm")
print(f"incidence       |alpha| <= {sensor.alpha_max_deg:g} deg, |beta| <= {sensor.beta_max_deg:g} deg")
print(f"laser fan       {sensor.fov_deg:g} deg, {sensor.points_per_line} points per line")
print(f"Var(d)          {sensor.var_d}")
print(f"Var(alpha)      {sensor.var_alpha}")
print(f"Var(beta)       {sensor.var_beta}")


# %% [markdown]
# ## Stand-off
#
# At normal incidence (`alpha = beta = 0`) the two angular terms are at their
# least, `c_alpha + c_beta`, and sigma follows the quadratic `Var(d)`. The
# shaded band is the depth of field; the dashed line is the range of least
# variance, `-a1 / (2 a2)` clipped to the band (`Sensor.best_standoff_mm`).

# %%
def sigma_um(d_mm, alpha_deg=0.0, beta_deg=0.0):
    """Modelled sigma along the beam in micrometres (the sensor's equation 8)."""
    return 1000.0 * np.sqrt(sensor.variance_mm2(d_mm, alpha_deg, beta_deg))


d = np.linspace(150.0, 260.0, 221)
fig, ax = plt.subplots(figsize=(7, 4))
ax.axvspan(sensor.standoff_min_mm, sensor.standoff_max_mm, color="tab:green", alpha=0.12, label="depth of field")
ax.plot(d, sigma_um(d), color="tab:blue", label="alpha = beta = 0")
ax.axvline(sensor.best_standoff_mm, color="k", linestyle="--", linewidth=0.8, label="best stand-off")
ax.set_xlabel("stand-off d (mm)")
ax.set_ylabel("sigma along the beam (um)")
ax.set_title("Modelled sigma against stand-off (paper, Figure 2)")
ax.legend()
plt.show()

# %%
best = sensor.best_standoff_mm
print(f"best stand-off          {best:.1f} mm")
print(f"floor (normal, best d)  {sigma_um(best):.3f} um")
print(f"normal at d = 170 mm    {sigma_um(170.0):.3f} um")
print(f"normal at d = 240 mm    {sigma_um(240.0):.3f} um")
print(f"worst admissible        {sigma_um(240.0, 35.0, 35.0):.3f} um  (d = 240 mm, alpha = beta = 35 deg)")

# %% [markdown]
# ## Incidence
#
# Both angular terms grow exponentially with the absolute angle and are
# symmetric about the normal (the paper's Figures 3 and 4); `alpha` has the
# steeper rate. The dotted lines are the admissible limits the planner
# enforces.

# %%
angle = np.linspace(-50.0, 50.0, 201)
fig, ax = plt.subplots(figsize=(7, 4))
ax.plot(angle, sigma_um(best, angle, 0.0), label="alpha (in the sweep plane), beta = 0")
ax.plot(angle, sigma_um(best, 0.0, angle), label="beta (across the sweep), alpha = 0")
for limit in (-sensor.alpha_max_deg, sensor.alpha_max_deg):
    ax.axvline(limit, color="k", linestyle=":", linewidth=0.8)
ax.set_xlabel("incidence angle (deg)")
ax.set_ylabel("sigma along the beam (um)")
ax.set_title(f"Modelled sigma against incidence at d = {best:.0f} mm (paper, Figures 3 and 4)")
ax.legend()
plt.show()

# %% [markdown]
# ## Eight degrees against the depth of field
#
# The paper (section 4.2) reads from its figures that an incidence of about 8
# degrees changes the accuracy as much as moving across the whole depth of
# field. With the fitted curves:

# %%
d_band = np.linspace(sensor.standoff_min_mm, sensor.standoff_max_mm, 701)
var_d_only = sensor.variance_mm2(d_band, 0.0, 0.0)
span_d = var_d_only.max() - var_d_only.min()
rise_alpha = sensor.variance_mm2(best, 8.0, 0.0) - sensor.variance_mm2(best, 0.0, 0.0)
rise_beta = sensor.variance_mm2(best, 0.0, 8.0) - sensor.variance_mm2(best, 0.0, 0.0)
print(f"Var over d in [170, 240] mm varies by  {span_d:.3e} mm^2")
print(f"alpha from 0 to 8 deg adds             {rise_alpha:.3e} mm^2")
print(f"beta  from 0 to 8 deg adds             {rise_beta:.3e} mm^2")

# %% [markdown]
# The three changes are of the same size, so the model supports the remark:
# the stand-off and the incidence are a real trade-off, and the planner treats
# it as one optimisation (the viewpoint program minimises the sum over the
# targets of a laser line) rather than a fixed rule such as "as close as
# allowed".
#
# ## Along one laser line
#
# Eight degrees is also the half-opening of this sensor's 16 degree fan. A
# flat surface seen square on, from a stand-off `d0`, is hit by the ray at fan
# angle `omega` at range `d0 / cos(omega)` and incidence `alpha = omega`: the
# ends of every line already sit 8 degrees off the normal. The line is
# `a = 2 d0 tan(gamma / 2)` long (section 4.2), so a farther stand-off buys a
# longer line, hence fewer passes, at the price of sigma everywhere on it.
# In the plot, the line's ends (8 degrees off the normal) lose more than the
# step from the best stand-off to the near field plane.

# %%
omega = np.linspace(-sensor.fov_deg / 2, sensor.fov_deg / 2, 161)
fig, ax = plt.subplots(figsize=(7, 4))
for d0 in (sensor.standoff_min_mm, best, sensor.standoff_max_mm):
    along_mm = d0 * np.tan(np.radians(omega))
    ax.plot(along_mm, sigma_um(d0 / np.cos(np.radians(omega)), omega, 0.0),
            label=f"d0 = {d0:.0f} mm, line length a = {2 * d0 * np.tan(np.radians(sensor.fov_deg / 2)):.1f} mm")
ax.set_xlabel("position along the laser line (mm)")
ax.set_ylabel("sigma along the beam (um)")
ax.set_title("A flat surface seen square on: sigma along one line")
ax.legend(fontsize=8)
plt.show()

# %% [markdown]
# ## The whole admissible window
#
# Sigma over stand-off and `alpha` (with `beta = 0`); the rectangle is the
# admissible window. The contours run almost parallel to the stand-off axis
# and crowd together at large `alpha`: across the window, sigma is governed by
# the incidence; the stand-off shows only within a few degrees of the normal,
# where the innermost contour closes around the best stand-off.

# %%
dd, aa = np.meshgrid(np.linspace(160.0, 250.0, 181), np.linspace(-45.0, 45.0, 181))
fig, ax = plt.subplots(figsize=(7, 4.5))
cs = ax.contourf(dd, aa, sigma_um(dd, aa, 0.0), levels=20, cmap="viridis")
fig.colorbar(cs, ax=ax, label="sigma (um)")
ax.add_patch(plt.Rectangle((sensor.standoff_min_mm, -sensor.alpha_max_deg),
                           sensor.standoff_max_mm - sensor.standoff_min_mm, 2 * sensor.alpha_max_deg,
                           fill=False, edgecolor="w", linewidth=1.5))
ax.set_xlabel("stand-off d (mm)")
ax.set_ylabel("alpha (deg)")
ax.set_title("Modelled sigma, beta = 0")
plt.show()
