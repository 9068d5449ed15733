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
# # 03 Accuracy against effort on one face
#
# Two knobs set how much scanning a face costs and how accurately it is
# measured:
#
# - the **specified accuracy** (`PlanOptions.accuracy_sigma_mm`): when the
#   predicted sigma of some area exceeds it, the planner splits the trajectory
#   into parallel ones that use the old one as an edge (the paper's section 4.3
#   and Figure 10 (c)), until the specification is met or can no longer be;
# - the **viewpoint spacing** `b` along a trajectory (`PlanOptions.spacing_mm`):
#   between two viewpoints the sensor scans the rectangle `R = a * b`
#   (section 4.2) with its orientation held, so a longer `b` means fewer
#   viewpoints, each one farther from the local normal at the ends of its move.
#
# Both are studied on one small doubly curved face: face 9 of the bundled
# `sunglasses_lens.igs` (a Geomagic freeform lens, about 450 mm^2). A third,
# the **polishing stations** the planner lays by default where cells stay
# above their accuracy floor (`PlanOptions.polish_rounds`, `polish_slack`), is
# studied last on the whole lens, with the scan time each plan costs.

# %%
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import scanplan

PARTS = Path("..", "data", "parts")
FACE = 9

part = scanplan.load_part(PARTS / "sunglasses_lens.igs")
sensor = scanplan.load_sensor("nrcc")
face = part.face(FACE)
print(f"face {FACE}: {face.area_mm2:.1f} mm^2, extent {np.round(face.bbox_mm[3:] - face.bbox_mm[:3], 1)} mm")


# %% [markdown]
# ## Specified accuracy
#
# The face is planned for a range of specifications, from loose (only
# coverage asked) down to just above the sensor's floor of 3.26 um, with the
# paper's passes alone (`polish_rounds=0`; by default the planner also lays
# polishing stations where cells stay more than 5 % above their accuracy floor).
# `share_meeting_spec` is the share of the face's area predicted to meet
# the specification; the uncovered area is broken down by reason.

# %%
def plan_face(**options):
    """The plan of the studied face alone (the whole part still forms the reach sphere), the paper's passes
    only: no polishing stations (those are laid where cells stay well above their accuracy floor whatever
    the specification, and would blur what the specification and the spacing do)."""
    return scanplan.plan_part(part, sensor, scanplan.PlanOptions(polish_rounds=0, **options), faces=[FACE])


specs_um = [None, 4.2, 4.0, 3.8, 3.7, 3.6, 3.5, 3.45, 3.4, 3.35, 3.3]
by_spec = [plan_face(accuracy_sigma_mm=None if s is None else s / 1000) for s in specs_um]

# %%
print(f"{'spec um':>8} {'traj':>5} {'vps':>5} {'meets %':>8} {'mean um':>8} {'worst um':>9}   uncovered mm^2")
for spec, p in zip(specs_um, by_spec):
    s = p.summary
    lost = ", ".join(f"{k} {v:.1f}" for k, v in sorted(s["uncovered_mm2"].items())) or "-"
    print(f"{'none' if spec is None else spec:>8} {s['trajectories']:>5} {s['viewpoints']:>5} "
          f"{100 * s['share_meeting_spec']:>8.1f} {1000 * s['mean_sigma_mm']:>8.3f} {1000 * s['max_sigma_mm']:>9.3f}   {lost}")

# %%
x = np.array([s for s in specs_um if s is not None])
runs = [p.summary for s, p in zip(specs_um, by_spec) if s is not None]
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
ax1.plot(x, [r["viewpoints"] for r in runs], "o-", label="viewpoints")
ax1.plot(x, [r["trajectories"] for r in runs], "s-", label="trajectories")
ax1.set_xlabel("specified sigma (um)")
ax1.set_ylabel("count")
ax1.invert_xaxis()
ax1.legend()
ax1.set_title("effort")
ax2.plot(x, [100 * r["share_meeting_spec"] for r in runs], "o-", color="tab:green")
ax2.set_xlabel("specified sigma (um)")
ax2.set_ylabel("area meeting the specification (%)")
ax2.invert_xaxis()
ax2.set_title("result")
fig.suptitle(f"sunglasses_lens.igs face {FACE}: tighter specification, more trajectories")
plt.show()

# %% [markdown]
# Reading the two panels together: a loose specification is met with the
# trajectories that coverage alone needs; tightening it adds parallel
# trajectories and lowers the predicted mean and worst sigma. A region counts
# as done once `PlanOptions.coverage_goal` (99 %) of its area meets the
# specification, so a loose specification may leave a sliver, reported as
# `not_covered` (digitizable, left once the goal was met). Close to the floor the
# splits stop paying: the area left is reported as `accuracy_unreachable`, the
# share meeting the specification falls steeply, and the effort no longer
# rises with it (in the table, the tightest one even ends with fewer
# trajectories). The specification worth asking of this face lies just above
# that knee.
#
# ## Viewpoint spacing
#
# With coverage only asked, the spacing `b` between the viewpoints of a
# trajectory is set explicitly. The default is the distance scanned in
# `profiles_per_viewpoint` laser lines, `128 * 5 mm/s / 20 Hz = 32 mm` for
# this sensor.

# %%
spacings_mm = [1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0]
by_spacing = [plan_face(spacing_mm=b) for b in spacings_mm]

# %%
print(f"{'b mm':>6} {'vps':>5} {'traj':>5} {'mean um':>8} {'worst um':>9}")
for b, p in zip(spacings_mm, by_spacing):
    s = p.summary
    print(f"{b:>6g} {s['viewpoints']:>5} {s['trajectories']:>5} {1000 * s['mean_sigma_mm']:>8.3f} {1000 * s['max_sigma_mm']:>9.3f}")

# %%
fig, ax = plt.subplots(figsize=(7, 4))
ax.semilogx(spacings_mm, [1000 * p.summary["mean_sigma_mm"] for p in by_spacing], "o-", label="mean sigma")
ax.semilogx(spacings_mm, [1000 * p.summary["max_sigma_mm"] for p in by_spacing], "s-", label="worst sigma")
ax.set_xlabel("viewpoint spacing b (mm)")
ax.set_ylabel("predicted sigma (um)")
ax2 = ax.twinx()
ax2.semilogx(spacings_mm, [p.summary["viewpoints"] for p in by_spacing], "^:", color="tab:gray", label="viewpoints")
ax2.set_ylabel("viewpoints")
ax.set_xticks(spacings_mm, [f"{b:g}" for b in spacings_mm])
ax.set_xticks([], minor=True)
lines = ax.get_legend_handles_labels()
more = ax2.get_legend_handles_labels()
ax.legend(lines[0] + more[0], lines[1] + more[1], loc="center right")
ax.set_title(f"sunglasses_lens.igs face {FACE}: predicted sigma against spacing")
plt.show()

# %% [markdown]
# On this curved face the held orientation costs accuracy as `b` grows: the
# mean sigma rises steadily with the spacing and the worst sigma rises beyond a
# few millimetres, while the number of viewpoints falls roughly as `1 / b`.
#
# Dense viewpoints on one trajectory and a second trajectory are two ways to
# spend effort on the same face. Side by side, the densest single trajectory
# and the cheapest plan with two trajectories from the first table:

# %%
dense = by_spacing[0].summary
two = next(p.summary for p in by_spec if p.summary["trajectories"] == 2)
for name, r in ((f"one trajectory, b = {spacings_mm[0]:g} mm", dense), ("two trajectories, default b", two)):
    print(f"{name:<30} {r['viewpoints']:>3} viewpoints  mean {1000 * r['mean_sigma_mm']:.3f} um  "
          f"worst {1000 * r['max_sigma_mm']:.3f} um")

# %% [markdown]
# The second trajectory buys the same mean sigma and a lower worst sigma with
# about a tenth of the viewpoints. Shrinking `b` removes only the error along
# the trajectory; what remains at `b = 1 mm` comes from across it, from the
# laser line's span over the curved face, and only narrower lines (more
# trajectories) reduce that: the refinement of the paper's Figure 10 (c).

# %% [markdown]
# ## Polishing stations
#
# After the paper's passes, the planner looks for cells measured more than
# `polish_slack` (5 %) above their accuracy floor, the least sigma any free
# sight line gives them, and lays stations of their own on such patches: in
# round `j` one per piece of the patch cut into `2^j`, a round kept only where
# it lowers the mean sigma (`scanplan.planning.surface`, step 7). The whole
# lens is planned with 0 to 3 rounds at the default slack, then with 3 rounds
# at other slacks; each plan is ordered (`scanplan.order_plan`) for its scan
# time, scanning at 5 mm/s and moving between scans at 50 mm/s.

# %%
floor_um = 1000 * float(np.sqrt(sensor.variance_mm2(sensor.best_standoff_mm, 0.0, 0.0)))
variants = [(r, 0.05) for r in range(4)] + [(3, slack) for slack in (0.02, 0.10, 0.20)]
by_polish = []
for rounds, slack in variants:
    plan = scanplan.plan_part(part, sensor, scanplan.PlanOptions(polish_rounds=rounds, polish_slack=slack))
    by_polish.append((plan.summary, scanplan.order_plan(plan, sensor).sequence["scan_time_s"]))

print(f"sensor floor (d = {sensor.best_standoff_mm:.0f} mm, normal incidence): {floor_um:.3f} um")
print(f"{'rounds':>6} {'slack':>6} {'traj':>5} {'vps':>5} {'scan s':>7} {'mean um':>8} {'worst um':>9} {'mean over floor':>16}")
for (rounds, slack), (s, seconds) in zip(variants, by_polish):
    mean_um = 1000 * s["mean_sigma_mm"]
    print(f"{rounds:>6} {slack:>6.2f} {s['trajectories']:>5} {s['viewpoints']:>5} {seconds:>7.0f} {mean_um:>8.3f} "
          f"{1000 * s['max_sigma_mm']:>9.3f} {mean_um / floor_um:>16.3f}")

# %%
fig, ax = plt.subplots(figsize=(7, 4))
for (rounds, slack), (s, seconds) in zip(variants, by_polish):
    ax.plot(seconds, 1000 * s["mean_sigma_mm"], "o" if slack == 0.05 else "s",
            color="tab:blue" if slack == 0.05 else "tab:orange")
    label = (f"{rounds} round" + "s" * (rounds != 1)) if slack == 0.05 else f"slack {slack:g}"
    ax.annotate(label, (seconds, 1000 * s["mean_sigma_mm"]), textcoords="offset points", xytext=(5, 4), fontsize=8)
ax.plot([], [], "o", color="tab:blue", label="0 to 3 rounds, slack 0.05")
ax.plot([], [], "s", color="tab:orange", label="3 rounds, other slacks")
ax.axhline(floor_um, color="tab:gray", linestyle=":", label="sensor floor")
ax.set_xlabel("estimated scan time (s)")
ax.set_ylabel("predicted mean sigma (um)")
ax.legend()
ax.set_title("sunglasses_lens.igs: polishing rounds and slack against scan time")
plt.show()

# %% [markdown]
# Without polishing the lens is scanned in under a minute; each round then
# adds stations and scan time for a mean sigma that falls by one to one and a
# half percent a round: the last few percent above the floor cost several
# times the scan time of the paper's passes. The slack is not monotone in
# effect: a tighter one marks more cells, which merge into one large patch per
# region (on this lens about 550 cells at 0.02 against 250, in several
# patches, at 0.05), so each station serves a wider patch and buys less; a
# looser one leaves more cells unpolished. Where scan time counts more than the last few
# percent of accuracy, `polish_rounds=0` (`scanplan plan --polish 0`) or a
# slack of 0.1 to 0.2 is the cheaper choice; the default asks for the best
# accuracy the planner can find.
