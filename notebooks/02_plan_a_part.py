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
# # 02 Planning a part
#
# From an IGES model to a sensing plan: load the bundled demonstration part
# (`freeform_hood.igs`, a closed solid with a doubly curved top, a
# semicircular cut-out and a round hole), plan it for a specified accuracy,
# and read what the plan says: how many viewpoints and trajectories, which
# share of the area meets the specification, and which regions cannot be
# digitized to it, with the reason. This is the library side of
# `scanplan plan data/parts/freeform_hood.igs --accuracy 0.0036`.
#
# The notebook runs from the `notebooks/` folder; the parts are in `../data/parts`.

# %%
import tempfile
from collections import defaultdict
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import scanplan
import scanplan.plotting

PARTS = Path("..", "data", "parts")

# %% [markdown]
# ## The part

# %%
part = scanplan.load_part(PARTS / "freeform_hood.igs")
sensor = scanplan.load_sensor("nrcc")
print(f"{part.system}: {len(part.faces)} faces {part.face_types()}, area {part.area_mm2:.0f} mm^2")
print("bounding box (mm):", np.round(part.bbox_mm, 1))

# %% [markdown]
# ## The plan
#
# The specified accuracy is a largest sigma of 3.6 um, about 10 % above the
# sensor's floor (3.26 um, notebook 01). Each face is planned on its own
# (section 4 of the paper): sweep direction from the face's bitmap, viewpoints
# placed by the viewpoint program, passes split until the specification is met
# or cannot be. By default the plan is made among obstacles
# (`PlanOptions.occlusion`): the part hides its own surfaces and stops the
# sensor head, each station is cut free of blocked sight lines, and a surface
# cell counts as measured only where the laser reaches it. This file is a set
# of trimmed surfaces (types 144/128), which does not say which side of a face
# is outside, so faces whose normals point into the material are turned
# outward first; the plan lists them in `plan.options["faces_turned"]`.

# %%
options = scanplan.PlanOptions(accuracy_sigma_mm=0.0036)
plan = scanplan.plan_part(part, sensor, options)

# %%
s = plan.summary
print(f"faces planned          {s['faces']}")
print(f"trajectories           {s['trajectories']}")
print(f"viewpoints             {s['viewpoints']}")
print(f"area                   {s['area_mm2']:.0f} mm^2")
print(f"meeting sigma <= {1000 * options.accuracy_sigma_mm:.1f} um {100 * s['share_meeting_spec']:.1f} %")
print(f"predicted mean sigma   {1000 * s['mean_sigma_mm']:.3f} um")
print(f"predicted worst sigma  {1000 * s['max_sigma_mm']:.3f} um")
for reason, area in sorted(s["uncovered_mm2"].items()):
    print(f"uncovered, {reason:<20} {area:.0f} mm^2")

# %%
print("planned among obstacles:", plan.options["occlusion"])
print("faces turned outward:   ", plan.options["faces_turned"] or "none")
occluded = s["uncovered_mm2"].get("occluded", 0.0)
print(f"occluded area:           {occluded:.0f} mm^2, {100 * occluded / s['area_mm2']:.1f} % of the part")

# %% [markdown]
# ## Face by face
#
# The plan's per-face summaries; the bounding box of each face tells where it
# sits on the part.

# %%
print(f"{'face':>5} {'area mm^2':>10} {'meets %':>8} {'mean um':>8} {'worst um':>9} {'viewpoints':>10}   x, y, z extent (mm)")
for fs in plan.faces:
    box = part.face(fs.face_id).bbox_mm
    extent = "  ".join(f"{lo:5.0f}..{hi:<4.0f}" for lo, hi in zip(box[:3], box[3:]))
    print(f"{fs.face_id:>5} {fs.area_mm2:>10.0f} {100 * fs.share_meeting_spec:>8.1f} "
          f"{1000 * fs.mean_sigma_mm:>8.3f} {1000 * fs.max_sigma_mm:>9.3f} {fs.viewpoints:>10}   {extent}")

# %% [markdown]
# ## What cannot be digitized to specification
#
# `plan.uncovered` lists regions of faces with a reason: `accuracy_unreachable`
# (measured, but no admissible pose meets the specified sigma),
# `not_covered` (no viewpoint of the plan measures it), `occluded` (the plan's
# poses do not see it past the part and the scene, or no free sight line within
# the incidence limits reaches it: the accuracy floor's search finds none), and, where
# they apply, `too_steep` and `out_of_reach`. Each region carries its outline
# in the face's parameter plane (`loops_uv`).

# %%
by_face = defaultdict(float)
for region in plan.uncovered:
    by_face[(region.face_id, region.reason)] += region.area_mm2
for (face_id, reason), area in sorted(by_face.items()):
    print(f"face {face_id:>4}  {reason:<22} {area:8.1f} mm^2  ({100 * area / part.face(face_id).area_mm2:5.1f} % of the face)")

# %% [markdown]
# The faces that fall short are the concave walls of the semicircular cut-out
# (faces 45 and 55) and of the round hole (faces 95 to 125; their extents are
# in the table above). Only the walls of the hole have `occluded` area, and at
# most 6 % of them meets the specification. Much of the rest is `not_covered`:
# a free sight line reaches it, steeply, through the hole's opening, but no pose
# of the plan measures it (`formulations/occlusion_cuts.md`, section 8). On the
# other faces less than 1 % is left.
# The face with the largest share left below specification, drawn in its
# parameter plane: the trimmed domain in grey, the uncovered regions coloured
# by reason.

# %%
shares = {fs.face_id: 1.0 - fs.share_meeting_spec for fs in plan.faces}
worst_face = max(shares, key=shares.get)
colors = {"accuracy_unreachable": "tab:red", "not_covered": "tab:orange", "too_steep": "tab:purple",
          "out_of_reach": "tab:brown", "occluded": "tab:gray"}
fig, ax = plt.subplots(figsize=(6, 5))
for loop in part.face(worst_face).domain.loops:
    closed = np.vstack([loop, loop[:1]])
    ax.plot(closed[:, 0], closed[:, 1], color="0.4", linewidth=1)
seen = set()
for region in plan.uncovered:
    if region.face_id != worst_face:
        continue
    for loop in region.loops_uv:
        uv = np.array(loop)
        ax.fill(uv[:, 0], uv[:, 1], color=colors.get(region.reason, "k"), alpha=0.5,
                label=None if region.reason in seen else region.reason.replace("_", " "))
        seen.add(region.reason)
ax.set_xlabel("u")
ax.set_ylabel("v")
ax.set_title(f"face {worst_face}: regions below specification")
ax.legend()
plt.show()

# %% [markdown]
# ## The viewpoints
#
# Each viewpoint carries the predicted sigma of the area it measures best.
# Their spread against the specification:

# %%
mean_um = np.array([1000 * vp.mean_sigma_mm for vp in plan.viewpoints if vp.mean_sigma_mm is not None])
fig, ax = plt.subplots(figsize=(7, 3.5))
ax.hist(mean_um, bins=40, color="tab:blue")
ax.axvline(1000 * options.accuracy_sigma_mm, color="k", linestyle="--", label="specification")
ax.set_xlabel("predicted mean sigma of a viewpoint's area (um)")
ax.set_ylabel("viewpoints")
ax.legend()
plt.show()
print(f"{mean_um.size} of {len(plan.viewpoints)} viewpoints measure some area best")
above = sorted({vp.face_id for vp in plan.viewpoints
                if vp.mean_sigma_mm is not None and vp.mean_sigma_mm > options.accuracy_sigma_mm})
print("faces of the viewpoints whose mean is above the specification:", above)

# %% [markdown]
# Most viewpoints sit just above the sensor's floor; those whose mean is above
# the specification belong to the concave walls found above.
#
# `scanplan.plotting.plot_plan` draws the part's tessellation with every
# viewpoint and a short piece of its beam, one colour per trajectory (compare
# the paper's Figures 8 and 12 (c)). Called without a file name it returns the
# matplotlib Figure.

# %%
mesh = part.tessellate(1e-3 * part.diagonal_mm)
fig = scanplan.plotting.plot_plan(mesh, plan, azim=-120.0)
plt.show()

# %% [markdown]
# ## The plan file
#
# Plans are written as JSON (`src/scanplan/data/plan.schema.json`) and read
# back validated against the schema; what is read back is the plan written.

# %%
path = Path(tempfile.mkdtemp()) / "freeform_hood_plan.json"
plan.write_json(path)
again = scanplan.read_plan(path)
print(f"{path.stat().st_size} bytes; read back: {len(again.viewpoints)} viewpoints, "
      f"same summary: {again.summary == plan.summary}, same text: {again.to_json() == plan.to_json()}")
