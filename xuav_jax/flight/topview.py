"""Top-view drawing of a scene's obstacles (footprints at and below the flight level)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.patches as mpatches  # noqa: E402
import numpy as np  # noqa: E402

from xuav_jax.scenes.layout import FLIGHT_ALTITUDE, WORKSPACE_HALF  # noqa: E402
from xuav_jax.sim import depth  # noqa: E402


def draw_obstacles(ax, model, altitude: float = FLIGHT_ALTITUDE) -> None:
    """Draw each obstacle's footprint: dark if it reaches ``altitude`` (a hazard), light if below."""
    arrays = depth.obstacle_arrays(model)
    for kind, a in arrays.items():
        for pos, ext, size, mat in zip(a["pos"], a["extent"], a["size"], a["mat"]):
            top, bottom = pos[2] + ext[2], pos[2] - ext[2]
            hazard = bottom <= altitude + 1.0 <= top + 2.0
            color = "#5a3d2b" if hazard else "#c8c0b0"
            if kind == "box":
                corners = np.array([[sx, sy, 0] for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]) * size
                pts = corners @ mat.T + pos
                ax.add_patch(mpatches.Polygon(pts[:, :2], closed=True, color=color, alpha=0.8, lw=0))
            elif kind == "capsule":
                ax.add_patch(mpatches.Circle(pos[:2], max(size[0], 0.6), color=color, alpha=0.9, lw=0))
            else:
                r = size[0]
                if hazard and abs(pos[2] - altitude) < r:
                    r = np.sqrt(r * r - (pos[2] - altitude) ** 2)
                ax.add_patch(mpatches.Circle(pos[:2], r, color="#2e7d32" if hazard else "#a5d6a7", alpha=0.7, lw=0))
    ax.add_patch(mpatches.Rectangle((-WORKSPACE_HALF, -WORKSPACE_HALF), 2 * WORKSPACE_HALF, 2 * WORKSPACE_HALF,
                                    fill=False, ls="--", color="k", lw=1))
    lim = WORKSPACE_HALF + 10
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
