"""``plan.png``: the fleet's trajectories in 3D and per facade (like the paper's Figures 2, 5 and 6)."""

from __future__ import annotations

import io
import itertools
import logging

import numpy as np

from swarmscan.planning.mission import Mission

log = logging.getLogger(__name__)


def _box_edges(lo: np.ndarray, hi: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    corners = np.array(list(itertools.product(*zip(lo, hi, strict=True))))
    edges = []
    for i, j in itertools.combinations(range(8), 2):
        if np.count_nonzero(corners[i] != corners[j]) == 1:
            edges.append((corners[i], corners[j]))
    return edges


def _runs(mask: np.ndarray, sortie: np.ndarray) -> list[np.ndarray]:
    """Index arrays of the contiguous stretches where ``mask`` holds and the sortie does not change."""
    out, cur = [], []
    for k in range(len(mask)):
        if mask[k] and (not cur or sortie[k] == sortie[cur[-1]]):
            cur.append(k)
            continue
        if cur:
            out.append(np.array(cur))
        cur = [k] if mask[k] else []
    if cur:
        out.append(np.array(cur))
    return out


def render_plan_png(mission: Mission, dpi: int = 110) -> bytes:
    """PNG bytes of a 2x2 figure: 3D view, front facade (x-z), roof (x-y), back facade (x-z); 2x3 with the
    left and right side facades (y-z) when the plan scans them."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    b = mission.building
    colors = plt.get_cmap("tab10" if len(mission.drones) <= 10 else "turbo")
    with_sides = any(w.segment in ("left", "right") for d in mission.drones for w in d.waypoints)
    cols = 3 if with_sides else 2
    fig = plt.figure(figsize=(19 if with_sides else 13, 10), dpi=dpi)
    ax3 = fig.add_subplot(2, cols, 1, projection="3d")
    ax_f = fig.add_subplot(2, cols, 2)
    ax_r = fig.add_subplot(2, cols, cols + 1)
    ax_b = fig.add_subplot(2, cols, cols + 2)
    panels = [(ax_f, "front", (0, 2)), (ax_r, "roof", (0, 1)), (ax_b, "back", (0, 2))]
    titles = [(ax_f, "front facade (seen from the front)", "z, m"), (ax_r, "roof (seen from above)", "y, m"),
              (ax_b, "back facade (x as in the world)", "z, m")]
    if with_sides:
        ax_sl = fig.add_subplot(2, cols, 3)
        ax_sr = fig.add_subplot(2, cols, 6)
        panels += [(ax_sl, "left", (1, 2)), (ax_sr, "right", (1, 2))]
        titles += [(ax_sl, "left side facade, x = x_min (y as in the world)", "z, m"),
                   (ax_sr, "right side facade, x = x_max (y as in the world)", "z, m")]
    for p, q in _box_edges(b.min, b.max):
        ax3.plot(*zip(p, q, strict=True), color="0.3", lw=1.0)
    n = len(mission.drones)
    for k, d in enumerate(mission.drones):
        c = colors(k / max(n - 1, 1)) if n > 10 else colors(k)
        pos = d.positions
        cap = np.array([w.capture for w in d.waypoints])
        seg = np.array([w.segment for w in d.waypoints])
        sortie = np.array([w.sortie for w in d.waypoints])
        ax3.plot(pos[:, 0], pos[:, 1], pos[:, 2], color=c, lw=0.8, label=d.id if n <= 12 else None)
        for ax, part, (i, j) in panels:
            m = seg == part
            if m.any():
                for run in _runs(m, sortie):  # one line per contiguous stretch, never across sorties
                    ax.plot(pos[run, i], pos[run, j], color=c, lw=0.8)
                mc = m & cap
                ax.plot(pos[mc, i], pos[mc, j], ".", color=c, ms=2.5)
        for s in (d.subarea.min[0], d.subarea.max[0]):
            for ax in (ax_f, ax_r, ax_b):
                ax.axvline(s, color=c, lw=0.5, ls=":")
    for ax, title, yl in titles:
        ax.set_title(title)
        ax.set_xlabel("y, m" if "side" in title else "x, m")
        ax.set_ylabel(yl)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, lw=0.3)
    ax_f.add_patch(plt.Rectangle((b.min[0], b.min[2]), b.size[0], b.size[2], fill=False, ec="0.3"))
    ax_b.add_patch(plt.Rectangle((b.min[0], b.min[2]), b.size[0], b.size[2], fill=False, ec="0.3"))
    ax_r.add_patch(plt.Rectangle((b.min[0], b.min[1]), b.size[0], b.size[1], fill=False, ec="0.3"))
    for ax, _part, _ij in panels[3:]:
        ax.add_patch(plt.Rectangle((b.min[1], b.min[2]), b.size[1], b.size[2], fill=False, ec="0.3"))
    ax3.set_xlabel("x, m")
    ax3.set_ylabel("y, m")
    ax3.set_zlabel("z, m")
    lo = np.minimum(b.min, np.min([d.positions.min(axis=0) for d in mission.drones], axis=0))
    hi = np.maximum(b.max, np.max([d.positions.max(axis=0) for d in mission.drones], axis=0))
    ax3.set_box_aspect(tuple(np.maximum(hi - lo, 1e-3)))
    if n <= 12:
        ax3.legend(loc="upper left", fontsize=7)
    p = mission.parameters
    fig.suptitle(f"{n} drone(s), D = {p.D_m:g} m, H = {p.H_m:.2f} m, G = {p.G_m:g} m, "
                 f"overlap {p.overlap_vertical:.0%} ({p.footprint_model} footprint), "
                 f"{'feasible' if mission.feasible else 'NOT feasible on one battery'}")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()
