"""Stage 1, image import: what is known about every image before photogrammetry starts.

Two sources: a run folder (the frame store gives each image its drone, the drone's known camera and the
pose the control center estimated in flight) or a plain folder of photos (no poses; intrinsics from EXIF
focal length when present, else a guessed field of view). Every image is opened and fully decoded here,
so that a truncated or unreadable file is reported by name before any expensive stage runs.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarmscan.errors import InputDataError
from swarmscan.geometry import CameraIntrinsics, Pose
from swarmscan.recon.config import ReconConfig

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = {".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp"}


@dataclass(frozen=True)
class ImageRecord:
    """One input image."""

    name: str
    """Path relative to the image root, with '/' separators: the image's name in the COLMAP database."""
    path: Path
    """Absolute path of the file."""
    camera_key: str
    """Images with the same key share one camera (one per drone, or per EXIF camera and size)."""
    intrinsics: CameraIntrinsics
    """Known (run folder, EXIF) or guessed intrinsics."""
    intrinsics_known: bool
    """True when the intrinsics come from the drone's calibration rather than EXIF or a guess."""
    T_world_cam_prior: Pose | None = None
    """Estimated pose from the flight (mission frame), or None for plain photos."""
    pos_std_m: float = float("nan")
    """Standard deviation of the prior position, metres (NaN: unknown)."""
    drone_id: str = ""
    """Drone that took the image ('' for plain photos)."""
    seq: int = -1
    """Sequence number in the drone's stream (-1 for plain photos)."""
    t_s: float = float("nan")
    """Capture time, seconds."""


@dataclass(frozen=True)
class ImageSet:
    """All images of one reconstruction, in a stable order (drone, seq or file name)."""

    image_root: Path
    """Folder the image names are relative to."""
    records: tuple[ImageRecord, ...]
    """The images."""
    source: str
    """``run`` or ``folder``."""

    @property
    def has_poses(self) -> bool:
        return all(r.T_world_cam_prior is not None for r in self.records) and len(self.records) > 0

    def by_name(self) -> dict[str, ImageRecord]:
        return {r.name: r for r in self.records}


def _check_readable(path: Path, expected_size: tuple[int, int] | None = None) -> tuple[str | None, tuple[int, int]]:
    """Fully decode ``path``; return (problem or None, (width, height))."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            im.load()
            size = im.size
    except (OSError, UnidentifiedImageError, ValueError, SyntaxError) as exc:
        return f"{path.name}: {exc}", (0, 0)
    if expected_size is not None and tuple(size) != tuple(expected_size):
        ew, eh = expected_size
        return f"{path.name}: size {size[0]}x{size[1]} differs from its camera's {ew}x{eh}", size
    return None, size


def _raise_or_skip(problems: list[tuple[Path, str]], cfg: ReconConfig, where: Path) -> set[Path]:
    if not problems:
        return set()
    listing = "; ".join(p for _, p in problems[:10])
    if len(problems) > 10:
        listing += f"; and {len(problems) - 10} more"
    if cfg.skip_bad_images:
        log.warning("skipping %d unreadable images in %s: %s", len(problems), where, listing)
        return {p for p, _ in problems}
    raise InputDataError(f"{len(problems)} unreadable or truncated images in {where}: {listing} "
                         f"(remove them or pass --skip-bad-images)")


def _check_count(n: int, cfg: ReconConfig, where: Path) -> None:
    if n == 0:
        raise InputDataError(f"no images in {where}: nothing to reconstruct")
    if n < cfg.min_images:
        raise InputDataError(f"only {n} usable images in {where}; photogrammetry needs at least {cfg.min_images} "
                             f"overlapping views")


def is_run_folder(path: Path) -> bool:
    return (Path(path) / "frames.sqlite").exists()


def image_name(frame, image_root: Path) -> str:
    """A stored frame's image name as the photogrammetry knows it (its path under ``image_root``, e.g.
    ``d0/000002.jpg``)."""
    try:
        return frame.image_path.resolve().relative_to(Path(image_root).resolve()).as_posix()
    except ValueError:
        raise InputDataError(f"frame {frame.drone_id}/{frame.seq} image {frame.image_path} lies outside "
                             f"{image_root}") from None


def load_run_folder(root: Path, cfg: ReconConfig) -> ImageSet:
    """Images, estimated poses and drone cameras from a run folder's frame store."""
    from swarmscan.center.store import FrameStore

    root = Path(root)
    store = FrameStore(root / "frames.sqlite", readonly=True)
    try:
        frames = list(store.frames())
    finally:
        store.close()
    image_root = root / "images"
    _check_count(len(frames), cfg, image_root)
    problems: list[tuple[Path, str]] = []
    for f in frames:
        if not f.image_path.exists():
            problems.append((f.image_path, f"{f.drone_id}/{f.image_path.name}: missing"))
            continue
        problem, _ = _check_readable(f.image_path, (f.intrinsics.width, f.intrinsics.height))
        if problem:
            problems.append((f.image_path, f"{f.drone_id}/{problem}"))
    skipped = _raise_or_skip(problems, cfg, image_root)
    records = []
    for f in frames:
        if f.image_path in skipped:
            continue
        name = image_name(f, image_root)
        T = f.T_world_cam
        ok_pose = bool(np.all(np.isfinite(T.t)) and np.all(np.isfinite(T.R)))
        records.append(ImageRecord(
            name=name, path=f.image_path, camera_key=f"drone:{f.drone_id}:{f.intrinsics.width}x{f.intrinsics.height}",
            intrinsics=f.intrinsics, intrinsics_known=True, T_world_cam_prior=T if ok_pose else None,
            pos_std_m=float(f.pos_std_m) if f.pos_std_m is not None else float("nan"),
            drone_id=f.drone_id, seq=int(f.seq), t_s=float(f.t_s)))
    _check_count(len(records), cfg, image_root)
    if cfg.mapping.smoothed_priors:
        records = _with_smoothed_centres(root, records)
    n_nopose = sum(r.T_world_cam_prior is None for r in records)
    if n_nopose:
        log.warning("%d of %d frames have no finite estimated pose; pose-guided matching is off", n_nopose,
                    len(records))
    log.info("imported %d frames of %d drones from %s", len(records), len({r.drone_id for r in records}), root)
    return ImageSet(image_root, tuple(records), "run")


def _with_smoothed_centres(root: Path, records: list[ImageRecord]) -> list[ImageRecord]:
    """The records with their prior centres from the drones' smoothed trajectories, where there are any (matched
    by time; the orientation stays the flight's, as the smoother keeps it)."""
    from dataclasses import replace

    from swarmscan.run_folder import RunFolder
    from swarmscan.trajectory_file import read_tum

    run = RunFolder(root)
    smoothed = {}
    for d in sorted({r.drone_id for r in records}):
        path = run.trajectory(d, "smoothed")
        if path.exists():
            tr = read_tum(path)
            smoothed[d] = (tr.t_s, tr.positions)
    if not smoothed:
        return records
    out, n = [], 0
    for r in records:
        tr = smoothed.get(r.drone_id)
        if tr is not None and r.T_world_cam_prior is not None:
            k = int(np.argmin(np.abs(tr[0] - r.t_s)))
            if abs(tr[0][k] - r.t_s) < 1e-3:
                r = replace(r, T_world_cam_prior=Pose(r.T_world_cam_prior.R, tr[1][k]))
                n += 1
        out.append(r)
    log.info("priors of %d of %d images from the smoothed trajectories of %s", n, len(records), ", ".join(smoothed))
    return out


def _exif_focal_px(path: Path, width: int) -> tuple[float | None, str]:
    """Focal length in pixels from EXIF (35 mm equivalent), and the camera model name."""
    from PIL import Image

    try:
        with Image.open(path) as im:
            exif = im.getexif()
            model = str(exif.get(0x0110, "") or "").strip()
            sub = exif.get_ifd(0x8769)
    except Exception:  # noqa: BLE001 - EXIF is optional and often malformed
        return None, ""
    f35 = sub.get(0xA405)
    if f35:
        try:
            f35 = float(f35)
        except (TypeError, ValueError):
            f35 = None
    if f35 and f35 > 0:
        return f35 / 36.0 * width, model
    return None, model


def load_image_folder(folder: Path, cfg: ReconConfig, exclude: Path | None = None) -> ImageSet:
    """Plain photos: no poses; intrinsics from EXIF focal length if present, else HFOV ``default_hfov_deg``."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputDataError(f"{folder} is not a folder")
    excl = exclude.resolve() if exclude else None
    paths = sorted(p for p in folder.rglob("*") if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES
                   and not p.name.startswith(".")
                   and not (excl and (excl == p.resolve().parent or excl in p.resolve().parents)))
    _check_count(len(paths), cfg, folder)
    problems: list[tuple[Path, str]] = []
    sizes: dict[Path, tuple[int, int]] = {}
    for p in paths:
        problem, size = _check_readable(p)
        if problem:
            problems.append((p, problem))
        else:
            sizes[p] = size
    skipped = _raise_or_skip(problems, cfg, folder)
    records = []
    n_guessed = 0
    for p in paths:
        if p in skipped:
            continue
        w, h = sizes[p]
        f_px, model = _exif_focal_px(p, w)
        if f_px is None:
            n_guessed += 1
            intr = CameraIntrinsics.from_fov(w, h, np.radians(cfg.default_hfov_deg))
            key = f"guess:{model}:{w}x{h}"
        else:
            intr = CameraIntrinsics(w, h, f_px, f_px, (w - 1) / 2.0, (h - 1) / 2.0)
            key = f"exif:{model}:{w}x{h}:{f_px:.1f}"
        records.append(ImageRecord(name=p.relative_to(folder).as_posix(), path=p, camera_key=key, intrinsics=intr,
                                   intrinsics_known=False))
    _check_count(len(records), cfg, folder)
    if n_guessed:
        log.info("%d of %d photos have no EXIF focal length: assuming HFOV %.0f deg (refined by bundle adjustment)",
                 n_guessed, len(records), cfg.default_hfov_deg)
    return ImageSet(folder, tuple(records), "folder")


def load_images(source: Path, cfg: ReconConfig, exclude: Path | None = None) -> ImageSet:
    """A run folder if it has a frame store, else a plain folder of photos."""
    source = Path(source)
    if not source.exists():
        raise InputDataError(f"{source} does not exist")
    if is_run_folder(source):
        return load_run_folder(source, cfg)
    return load_image_folder(source, cfg, exclude=exclude)
