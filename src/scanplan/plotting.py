"""Figures of parts and plans; the only module that imports matplotlib (lazily).

Install the plotting extra with ``pip install 'scanplan[plot]'``.
"""

from __future__ import annotations

import os

import numpy as np

from scanplan.errors import MissingDependency

__all__ = ["plot_plan"]


def _pyplot():
    try:
        import matplotlib.pyplot as plt  # its own backend choice: Agg without a display, inline in Jupyter
    except ImportError:
        raise MissingDependency("matplotlib", "plot", "Plotting") from None
    return plt


def plot_plan(part_mesh, plan, path: str | os.PathLike | None = None, *, boresight_mm: float = 40.0, elev: float = 30.0,
              azim: float = -60.0):
    """Draw a part's mesh with a plan's viewpoints and their beams, coloured by trajectory.

    Parameters
    ----------
    part_mesh : scanplan.mesh.PartMesh
        In the plan's frame.
    plan : scanplan.plan.Plan
    path : str or path-like, optional
        Image file (PNG, SVG, PDF by extension); the figure is written and closed.
    boresight_mm : float
        Length of the drawn beam of each viewpoint.

    Returns
    -------
    matplotlib.figure.Figure or None
        The figure when no ``path`` is given (for a notebook), else None.
    """
    plt = _pyplot()
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    fig = plt.figure(figsize=(9, 7))
    ax = fig.add_subplot(projection="3d")
    tri = np.asarray(part_mesh.mesh.triangles)
    ax.add_collection3d(Poly3DCollection(tri, facecolor=(0.75, 0.78, 0.82, 0.6), edgecolor=(0.4, 0.4, 0.45, 0.15), linewidth=0.1))
    pos = np.array([vp.position_mm for vp in plan.viewpoints]).reshape(-1, 3)
    bore = np.array([vp.boresight for vp in plan.viewpoints]).reshape(-1, 3)
    traj = np.array([vp.trajectory_id for vp in plan.viewpoints])
    cmap = plt.get_cmap("tab20")
    for t in np.unique(traj):
        sel = traj == t
        ax.plot(*pos[sel].T, "-o", color=cmap(int(t) % 20), markersize=2.5, linewidth=0.8)
        for p, b in zip(pos[sel], bore[sel]):
            q = p + boresight_mm * b
            ax.plot([p[0], q[0]], [p[1], q[1]], [p[2], q[2]], color=cmap(int(t) % 20), linewidth=0.5, alpha=0.7)
    allpts = np.vstack([tri.reshape(-1, 3), pos]) if pos.size else tri.reshape(-1, 3)
    lo, hi = allpts.min(axis=0), allpts.max(axis=0)
    c, r = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo))
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.view_init(elev=elev, azim=azim)
    s = plan.summary
    mean = "-" if s["mean_sigma_mm"] is None else f"{1000 * s['mean_sigma_mm']:.2f} um"
    ax.set_title(f"{plan.part['path']}: {s['viewpoints']} viewpoints, {s['trajectories']} trajectories, mean sigma {mean}")
    fig.tight_layout()
    if path is None:
        return fig
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return None
