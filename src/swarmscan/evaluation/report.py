"""``report.html``: one self-contained page of a run (figures embedded as PNG), for a person to look at.

Sections, each present only when its inputs exist: the key figures, the plan and other figures the
run folder already holds, trajectories true vs estimated with their errors over time, facade coverage,
a preview of the reconstructed model, and every section of ``metrics.json`` as a table.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import io
import json
import logging
from pathlib import Path

import numpy as np

from swarmscan.run_folder import RunFolder, atomic_write_text

log = logging.getLogger(__name__)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _fig_to_b64(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    _plt().close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _img(b64: str, alt: str) -> str:
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{b64}">'


_TRAJECTORY_KINDS = (("est", "-", "as flown"), ("smoothed", "--", "smoothed after the flight"),
                     ("photogrammetry", ":", "smoothed on the model"))
"""The estimated trajectories a run folder may hold, with their line style and name in the error figure."""


def error_curves(rf: RunFolder, drone: str, gt) -> list[tuple[str, str, str, dict]]:
    """(kind, line style, name, ``trajectory_errors``) of each of ``drone``'s estimated trajectories in the run
    folder (as flown, smoothed, on the model), for the error figure; a broken file is logged and left out."""
    from swarmscan.evaluation.trajectory import trajectory_errors

    out = []
    for kind, style, what in _TRAJECTORY_KINDS:
        path = rf.trajectory(drone, kind)
        if not path.exists():
            continue
        try:
            out.append((kind, style, what, trajectory_errors(path, gt)))
        except Exception as exc:  # noqa: BLE001 - a broken file must not stop the report
            log.warning("report: %s trajectory errors of %s unavailable: %s", kind, drone, exc)
    return out


def trajectory_figures(rf: RunFolder) -> list[tuple[str, str]]:
    """(caption, base64 PNG): top view and height of true vs estimated paths; position error over time."""
    from swarmscan.evaluation.trajectory import read_tum

    if not rf.trajectories.is_dir():
        return []
    drones = sorted(p.name[: -len(".est.tum")] for p in rf.trajectories.glob("*.est.tum"))
    if not drones:
        return []
    plt = _plt()
    fig, (ax_xy, ax_z) = plt.subplots(1, 2, figsize=(12, 4.8), constrained_layout=True)
    fig_e, ax_e = plt.subplots(figsize=(12, 3.2), constrained_layout=True)
    have_err = False
    for k, d in enumerate(drones):
        col = f"C{k % 10}"
        est = read_tum(rf.trajectory(d, "est"))
        pe = est.positions
        ax_xy.plot(pe[:, 0], pe[:, 1], "--", color=col, lw=1, label=f"{d} estimated")
        ax_z.plot(est.t_s, pe[:, 2], "--", color=col, lw=1)
        gt_path = rf.trajectory(d, "gt")
        if gt_path.exists():
            gt = read_tum(gt_path)
            pg = gt.positions
            ax_xy.plot(pg[:, 0], pg[:, 1], "-", color=col, lw=1.5, label=f"{d} true")
            ax_z.plot(gt.t_s, pg[:, 2], "-", color=col, lw=1.5)
            for kind, style, what, e in error_curves(rf, d, gt):
                ax_e.plot(e["t_s"], np.asarray(e["errors_m"]) * 100, style, color=col, lw=1 if kind != "est" else 1.3,
                          label=f"{d} {what}: MAE {e['mae_m'] * 100:.1f} ± {e['std_m'] * 100:.1f} cm")
                have_err = True
    box = _building_box(rf)
    if box is not None:
        x0, y0 = box.min[:2]
        x1, y1 = box.max[:2]
        ax_xy.fill([x0, x1, x1, x0], [y0, y0, y1, y1], color="0.8", zorder=0, label="building")
    ax_xy.set_aspect("equal", adjustable="datalim")
    ax_xy.set_xlabel("x (m)")
    ax_xy.set_ylabel("y (m)")
    ax_xy.set_title("Top view")
    ax_xy.legend(fontsize=7, ncol=2)
    ax_z.set_xlabel("time (s)")
    ax_z.set_ylabel("height z (m)")
    ax_z.set_title("Height over time (solid: true, dashed: estimated)")
    out = [("Trajectories, true vs estimated", _fig_to_b64(fig))]
    if have_err:
        ax_e.set_xlabel("time (s)")
        ax_e.set_ylabel("position error (cm)")
        ax_e.set_title("Localisation error over time (mission frame, no alignment)")
        ax_e.legend(fontsize=8)
        out.append(("Position error of the estimated trajectories", _fig_to_b64(fig_e)))
    else:
        _plt().close(fig_e)
    return out


def _building_box(rf: RunFolder):
    if not rf.true_mesh.exists():
        return None
    try:
        from swarmscan.evaluation.recon_metrics import building_box_of, load_true_mesh

        return building_box_of(rf, load_true_mesh(rf.true_mesh))
    except Exception:  # noqa: BLE001
        return None


def splat_render(pts: np.ndarray, cols: np.ndarray | None, T_world_cam, K, splat_px: int = 2) -> np.ndarray:
    """Z-buffered point splatting of a coloured cloud through a pinhole camera: (H, W, 3) uint8, white ground."""
    img = np.full((K.height, K.width, 3), 255, np.uint8)
    p_cam = T_world_cam.inverse().apply(pts)
    uv, z = K.project(p_cam)
    ok = z > 0.1
    u = np.round(uv[ok, 0]).astype(int)
    v = np.round(uv[ok, 1]).astype(int)
    z = z[ok]
    c = cols[ok] if cols is not None else np.tile([90, 90, 90], (len(z), 1)).astype(np.uint8)
    order = np.argsort(-z)  # far first, near overwrite
    u, v, c = u[order], v[order], c[order]
    for du in range(splat_px):
        for dv in range(splat_px):
            uu, vv = u + du, v + dv
            m = (uu >= 0) & (uu < K.width) & (vv >= 0) & (vv < K.height)
            img[vv[m], uu[m]] = c[m]
    return img


def model_preview(rf: RunFolder, max_points: int = 400000) -> str | None:
    """The dense (else sparse) cloud splatted from two virtual viewpoints around it, base64 PNG."""
    from swarmscan.geometry import CameraIntrinsics, look_at
    from swarmscan.recon.ply import read_points_ply

    for p in (rf.dense / "fused.ply", rf.sparse / "points.ply", rf.model_ply):
        if p.exists():
            pts, cols = read_points_ply(p)
            break
    else:
        return None
    if len(pts) == 0:
        return None
    if len(pts) > max_points:
        idx = np.random.default_rng(0).choice(len(pts), max_points, replace=False)
        pts = pts[idx]
        cols = cols[idx] if cols is not None else None
    box = _building_box(rf)
    if box is not None:  # frame the building, not the car park around it
        near = box.contains(pts, 1.5)
        if near.sum() > 1000:
            pts, cols = pts[near], (cols[near] if cols is not None else None)
    lo, hi = np.percentile(pts, 0.5, axis=0), np.percentile(pts, 99.5, axis=0)
    keep = np.all((pts >= lo) & (pts <= hi), axis=1)
    pts, cols = pts[keep], (cols[keep] if cols is not None else None)
    centre = 0.5 * (lo + hi)
    radius = 0.5 * float(np.linalg.norm(hi - lo))
    K = CameraIntrinsics.from_fov(640, 480, np.radians(55))
    dist = radius / np.tan(np.radians(55) / 2) * 1.05
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6), constrained_layout=True)
    views = (("front-right, from above", np.array([0.55, -0.75, 0.38])),
             ("front-left, low", np.array([-0.6, -0.78, 0.15])))
    for ax, (title, d) in zip(axes, views, strict=True):
        d = d / np.linalg.norm(d)
        T = look_at(centre + d * dist, centre)
        ax.imshow(splat_render(pts, cols, T, K))
        ax.set_title(f"{p.name} ({len(pts)} points), {title}")
        ax.axis("off")
    return _fig_to_b64(fig)


def _flatten(d, prefix: str = "") -> list[tuple[str, str]]:
    rows = []
    if isinstance(d, dict):
        for k, v in d.items():
            rows += _flatten(v, f"{prefix}.{k}" if prefix else str(k))
    elif isinstance(d, list):
        if len(d) <= 6 and all(not isinstance(v, (dict, list)) for v in d):
            rows.append((prefix, ", ".join(_fmt(v) for v in d)))
        elif all(isinstance(v, dict) for v in d) and len(d) <= 20:
            for i, v in enumerate(d):
                rows += _flatten(v, f"{prefix}[{i}]")
        else:
            rows.append((prefix, f"[{len(d)} values]"))
    else:
        rows.append((prefix, _fmt(d)))
    return rows


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _table(rows: list[tuple[str, str]]) -> str:
    body = "".join(f"<tr><td>{html.escape(k)}</td><td>{html.escape(v)}</td></tr>" for k, v in rows)
    return f"<table><tr><th>metric</th><th>value</th></tr>{body}</table>"


def _key_figures(metrics: dict) -> list[tuple[str, str]]:
    rows = []
    rec = metrics.get("reconstruction", {})
    if "registered" in rec:
        rows.append(("registered images", f"{rec['registered']}/{rec['images']} ({rec['registered_fraction']:.1%})"))
    cams = rec.get("cameras", {})
    if "scale_error" in cams:
        rows.append(("metric scale error", f"{cams['scale_error']:.2%}"))
        rows.append(("camera error in mission frame (median)", f"{cams['position_mission_frame']['median_m']:.3f} m"))
    dense = rec.get("dense", {})
    if dense.get("num_points"):
        rows.append(("accuracy median / p90", f"{dense['accuracy_median_m'] * 100:.1f} / "
                                              f"{dense['accuracy_p90_m'] * 100:.1f} cm"))
        for cm in ("2cm", "5cm", "10cm"):
            if f"fscore_{cm}" in dense:
                rows.append((f"completeness / F-score @ {cm}",
                             f"{dense[f'completeness_{cm}']:.1%} / {dense[f'fscore_{cm}']:.1%}"))
    for label, what in (("dense_aligned", "after the cameras' similarity to the truth"),
                        ("dense_refined", "that similarity refined on the surface (Tanks and Temples)")):
        m = rec.get(label, {})
        if m.get("num_points") and "fscore_5cm" in m:
            seen = (f", {m['completeness_seen_5cm']:.1%} of the surface seen by 2+ cameras"
                    if "completeness_seen_5cm" in m else "")
            rows.append((f"{what}: accuracy median, completeness / F-score @ 5cm",
                         f"{m['accuracy_median_m'] * 100:.1f} cm, {m['completeness_5cm']:.1%}{seen} / "
                         f"{m['fscore_5cm']:.1%}"))
    for d, e in metrics.get("trajectory_errors", {}).items():
        if isinstance(e, dict) and "mae_m" in e:
            rows.append((f"{d} localisation MAE ± std", f"{e['mae_m']:.3f} ± {e['std_m']:.3f} m"))
    for section, what in (("smoothing", "smoothed after the flight on the target sightings"),
                          ("smoothing_with_model", "smoothed on the model put on the targets")):
        for d, e in metrics.get(section, {}).items():
            if isinstance(e, dict) and "mae_m" in e:
                rows.append((f"{d} MAE ± std, max, {what}", f"{e['mae_m']:.3f} ± {e['std_m']:.3f} m, "
                                                           f"{e['max_m']:.3f} m"))
    rt = metrics.get("reconstruct", {})
    if "total_seconds" in rt:
        rows.append(("offline reconstruction time (last run)", f"{rt['total_seconds']:.0f} s"))
    return rows


CSS = """body{font-family:system-ui,sans-serif;max-width:1300px;margin:2em auto;color:#222}
h1{margin-bottom:0}.sub{color:#666}img{max-width:100%;border:1px solid #ddd;margin:.5em 0}
table{border-collapse:collapse;margin:.5em 0 1.5em}td,th{border:1px solid #ccc;padding:3px 8px;font-size:13px}
th{background:#f0f0f0;text-align:left}td:last-child{text-align:right;font-family:monospace}"""


def write_report(run_root: Path, out: Path | None = None) -> Path:
    """Write the report of a run folder; returns its path (default ``RUN/report.html``)."""
    rf = RunFolder(Path(run_root))
    if not rf.root.is_dir():
        from swarmscan.errors import InputDataError

        raise InputDataError(f"{rf.root} is not a run folder")
    metrics = json.loads(rf.metrics.read_text()) if rf.metrics.exists() else {}
    parts = [f"<h1>SwarmScan run: {html.escape(rf.root.name)}</h1>",
             f"<p class=sub>{html.escape(str(rf.root))} — report written {_dt.datetime.now():%Y-%m-%d %H:%M}</p>"]
    key = _key_figures(metrics)
    if key:
        parts += ["<h2>Key figures</h2>", _table(key)]
    figures = sorted(p for p in rf.root.glob("*.png") if p.name != "coverage.png")
    plan = [p for p in figures if "plan" in p.name] + [p for p in figures if "plan" not in p.name]
    if plan:
        parts.append("<h2>Plan and flight figures</h2>")
        for p in plan:
            parts += [f"<h3>{html.escape(p.stem)}</h3>", _img(base64.b64encode(p.read_bytes()).decode(), p.stem)]
    for caption, b64 in trajectory_figures(rf):
        parts += [f"<h2>{html.escape(caption)}</h2>", _img(b64, caption)]
    cov = rf.root / "coverage.png"
    if not cov.exists() and rf.true_mesh.exists() and rf.frames_db.exists():
        try:
            from swarmscan.evaluation.coverage import run_coverage

            run_coverage(rf.root)
        except Exception as exc:  # noqa: BLE001 - the report shows what it can
            log.warning("report: coverage unavailable: %s", exc)
    if cov.exists():
        parts += ["<h2>Facade coverage</h2>", "<p>Number of stored images seeing each 25 cm cell of the true "
                  "surface (grey: no surface).</p>", _img(base64.b64encode(cov.read_bytes()).decode(), "coverage")]
    prev = model_preview(rf)
    if prev:
        parts += ["<h2>Model preview</h2>", _img(prev, "model preview")]
        if rf.model_glb.exists():
            parts.append(f"<p>Mesh: <code>{html.escape(str(rf.model_glb))}</code> (open in any glTF viewer).</p>")
    for section, values in metrics.items():
        parts += [f"<h2>Metrics: {html.escape(section)}</h2>", _table(_flatten(values))]
    page = (f"<!doctype html><html><head><meta charset=utf-8><title>SwarmScan {html.escape(rf.root.name)}</title>"
            f"<style>{CSS}</style></head><body>{''.join(parts)}</body></html>")
    path = Path(out) if out else rf.report
    atomic_write_text(path, page)
    return path
