"""Figure 9 of the paper for our runs: true vs estimated trajectories of every drone."""

from __future__ import annotations

import io

import numpy as np

from swarmscan.geometry import Box3


def trajectories_png(tracks: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]], building: Box3,
                     dpi: int = 110) -> bytes:
    """PNG of ``{drone: (estimated (N,3), true (M,3), planned (K,3))}`` in 3D, top view and front view."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(15, 5))
    ax3 = fig.add_subplot(1, 3, 1, projection="3d")
    ax_top = fig.add_subplot(1, 3, 2)
    ax_front = fig.add_subplot(1, 3, 3)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    lo, hi = building.min, building.max
    for k, (d, (est, gt, plan)) in enumerate(tracks.items()):
        c = colors[k % len(colors)]
        for ax, (i, j) in ((ax_top, (0, 1)), (ax_front, (0, 2))):
            ax.plot(plan[:, i], plan[:, j], ":", color="0.6", lw=0.8)
            ax.plot(gt[:, i], gt[:, j], "-", color=c, lw=1.2, label=f"{d} true")
            ax.plot(est[:, i], est[:, j], "--", color="k", lw=0.7, alpha=0.7, label=f"{d} estimated")
        ax3.plot(gt[:, 0], gt[:, 1], gt[:, 2], "-", color=c, lw=1.0, label=f"{d} true")
        ax3.plot(est[:, 0], est[:, 1], est[:, 2], "--", color="k", lw=0.6, alpha=0.7)
    xs = [lo[0], hi[0], hi[0], lo[0], lo[0]]
    ax_top.plot(xs, [lo[1], lo[1], hi[1], hi[1], lo[1]], color="0.5", lw=1)
    ax_front.plot(xs, [lo[2], lo[2], hi[2], hi[2], lo[2]], color="0.5", lw=1)
    ax_top.set(title="top view (plan dotted, rough bounds grey)", xlabel="x, m", ylabel="y, m", aspect="equal")
    ax_front.set(title="front view", xlabel="x, m", ylabel="z, m", aspect="equal")
    ax3.set(title="true (colour) vs estimated (dashed)", xlabel="x", ylabel="y", zlabel="z")
    ax_top.legend(fontsize=7, loc="best")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    return buf.getvalue()
