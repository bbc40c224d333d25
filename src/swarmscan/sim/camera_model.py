"""What a real camera does to the ideal render: lens distortion, exposure changes and sensor noise.

The renderers draw ideal pinhole images. A real low-cost drone camera bends straight lines (radial and
tangential distortion, OpenCV's Brown-Conrady model), drifts in exposure as its auto-exposure reacts,
and adds noise that grows with brightness (shot noise) on top of a constant floor (read noise). Visual
odometry must cope with all three, so the simulator applies them here, after rendering. Every random
function takes a ``numpy.random.Generator`` so runs are reproducible per drone.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from swarmscan.errors import ConfigError
from swarmscan.geometry import CameraIntrinsics, Pose

log = logging.getLogger(__name__)


# ----------------------------------------------------------------------------------------------
# Lens distortion
# ----------------------------------------------------------------------------------------------


class DistortionRemap:
    """Turns ideal renders into images of a distorted camera (OpenCV model) by remapping.

    For every pixel of the distorted output image we find where its ray lands in an ideal pinhole
    image (``cv2.undistortPoints``) and sample there. Barrel distortion sees more than the pinhole of
    the same focal length, so the ideal image is rendered on a larger canvas (``render_intrinsics``)
    that covers every needed ray.
    """

    def __init__(self, intrinsics: CameraIntrinsics, margin_px: int = 2) -> None:
        import cv2

        self.intrinsics = intrinsics
        W, H = intrinsics.width, intrinsics.height
        uu, vv = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
        pts = np.stack([uu.ravel(), vv.ravel()], axis=1).reshape(-1, 1, 2)
        und = cv2.undistortPoints(pts, intrinsics.K, intrinsics.dist_coeffs).reshape(-1, 2)  # normalized x/z, y/z
        u_ideal = und[:, 0] * intrinsics.fx + intrinsics.cx
        v_ideal = und[:, 1] * intrinsics.fy + intrinsics.cy
        if not (np.all(np.isfinite(u_ideal)) and np.all(np.isfinite(v_ideal))):
            raise ConfigError("lens distortion coefficients give no valid undistortion over the image")
        x0 = int(np.floor(min(u_ideal.min(), 0))) - margin_px
        y0 = int(np.floor(min(v_ideal.min(), 0))) - margin_px
        x1 = int(np.ceil(max(u_ideal.max(), W - 1))) + margin_px
        y1 = int(np.ceil(max(v_ideal.max(), H - 1))) + margin_px
        if (x1 - x0) > 4 * W or (y1 - y0) > 4 * H:
            raise ConfigError("lens distortion too strong: the ideal view would need more than 4x the image size")
        self.render_intrinsics = CameraIntrinsics(x1 - x0 + 1, y1 - y0 + 1, intrinsics.fx, intrinsics.fy,
                                                  intrinsics.cx - x0, intrinsics.cy - y0)
        """Ideal pinhole camera to render with (same focal length, larger canvas, shifted principal point)."""
        self.map_x = (u_ideal - x0).reshape(H, W).astype(np.float32)
        self.map_y = (v_ideal - y0).reshape(H, W).astype(np.float32)

    def apply(self, ideal_rgb: np.ndarray) -> np.ndarray:
        """Distorted (H, W, 3) image from an ideal render made with :attr:`render_intrinsics`."""
        import cv2

        return cv2.remap(ideal_rgb, self.map_x, self.map_y, interpolation=cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REPLICATE)

    def apply_depth(self, ideal_depth: np.ndarray) -> np.ndarray:
        """Depth seen by the distorted camera's pixels (nearest neighbour: no mixing across edges)."""
        import cv2

        return cv2.remap(ideal_depth, self.map_x, self.map_y, interpolation=cv2.INTER_NEAREST,
                         borderMode=cv2.BORDER_REPLICATE)


_REMAPS: dict[CameraIntrinsics, DistortionRemap] = {}


def distortion_remap(intrinsics: CameraIntrinsics) -> DistortionRemap:
    """A cached :class:`DistortionRemap` for ``intrinsics`` (building one costs ~0.1 s at 640x480)."""
    r = _REMAPS.get(intrinsics)
    if r is None:
        if len(_REMAPS) > 16:
            _REMAPS.clear()
        r = DistortionRemap(intrinsics)
        _REMAPS[intrinsics] = r
    return r


def render_camera(renderer, T_world_cam: Pose, intrinsics: CameraIntrinsics):
    """Render what the (possibly distorted) camera sees: ideal render, then lens distortion if any."""
    from swarmscan.sim.render import RenderResult

    if not intrinsics.has_distortion:
        return renderer.render(T_world_cam, intrinsics)
    remap = distortion_remap(intrinsics)
    ideal = renderer.render(T_world_cam, remap.render_intrinsics)
    return RenderResult(remap.apply(ideal.rgb), remap.apply_depth(ideal.depth_m))


# ----------------------------------------------------------------------------------------------
# Exposure and noise
# ----------------------------------------------------------------------------------------------


@dataclass
class CameraEffectsConfig:
    """Image degradations of a low-cost drone camera."""

    read_noise_dn: float = 1.5
    """Standard deviation of the signal-independent noise floor, in 8-bit digital numbers."""
    shot_noise_gain: float = 0.08
    """Shot-noise scale: variance grows as gain x signal (DN); 0 disables it."""
    exposure_sigma: float = 0.08
    """Long-run standard deviation of the relative exposure gain (0.08: +-8 %)."""
    exposure_tau_s: float = 4.0
    """Correlation time of the exposure drift, seconds (auto-exposure reacts slowly)."""
    vignetting: float = 0.15
    """Brightness loss at the image corners relative to the centre (0: none)."""

    @staticmethod
    def from_dict(d: dict | None) -> CameraEffectsConfig:
        d = dict(d or {})
        known = set(CameraEffectsConfig.__dataclass_fields__)
        unknown = sorted(set(d) - known)
        if unknown:
            raise ConfigError(f"unknown camera effect option(s): {', '.join(unknown)}")
        cfg = CameraEffectsConfig(**{k: float(v) for k, v in d.items()})
        for k in known:
            if getattr(cfg, k) < 0:
                raise ConfigError(f"camera effect {k} must not be negative")
        if cfg.exposure_tau_s == 0:
            raise ConfigError("camera effect exposure_tau_s must be positive")
        return cfg


class ExposureDrift:
    """Slow random exposure gain of one drone's camera: an Ornstein-Uhlenbeck process in log-gain."""

    def __init__(self, cfg: CameraEffectsConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.rng = rng
        self.log_gain = float(rng.normal(0.0, cfg.exposure_sigma)) if cfg.exposure_sigma > 0 else 0.0
        self.t_s: float | None = None

    def gain_at(self, t_s: float) -> float:
        """Gain at time ``t_s`` (call with non-decreasing times; exact OU transition for any step)."""
        if self.t_s is not None and t_s > self.t_s and self.cfg.exposure_sigma > 0:
            a = np.exp(-(t_s - self.t_s) / self.cfg.exposure_tau_s)
            kick = self.cfg.exposure_sigma * np.sqrt(1 - a * a) * self.rng.standard_normal()
            self.log_gain = a * self.log_gain + kick
        self.t_s = t_s if self.t_s is None else max(self.t_s, t_s)
        return float(np.exp(self.log_gain))


def apply_exposure(rgb: np.ndarray, gain: float) -> np.ndarray:
    """Scale brightness by ``gain`` with saturation, (H, W, 3) uint8 -> uint8."""
    out = rgb.astype(np.float32) * np.float32(gain)
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


def vignette(rgb: np.ndarray, strength: float) -> np.ndarray:
    """Darken towards the corners by ``strength`` (cos^4-like falloff approximated by a quadratic)."""
    if strength <= 0:
        return rgb
    H, W = rgb.shape[:2]
    y = (np.arange(H, dtype=np.float32) - (H - 1) / 2) / ((H - 1) / 2)
    x = (np.arange(W, dtype=np.float32) - (W - 1) / 2) / ((W - 1) / 2)
    r2 = (x[None, :] ** 2 + y[:, None] ** 2) / 2.0
    f = 1.0 - strength * r2
    return np.clip(rgb.astype(np.float32) * f[..., None] + 0.5, 0, 255).astype(np.uint8)


def add_noise(rgb: np.ndarray, rng: np.random.Generator, read_noise_dn: float = 1.5,
              shot_noise_gain: float = 0.08) -> np.ndarray:
    """Sensor noise: Gaussian read noise plus signal-dependent shot noise (Gaussian approximation)."""
    img = rgb.astype(np.float32)
    var = np.float32(read_noise_dn**2) + np.float32(shot_noise_gain) * img
    noise = rng.standard_normal(img.shape, dtype=np.float32) * np.sqrt(var)
    return np.clip(img + noise + 0.5, 0, 255).astype(np.uint8)


_IH4_STD = float(np.sqrt(4 * (256**2 - 1) / 12.0))


def fast_normal(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Approximately standard-normal float32 noise, about 3x faster than ``rng.standard_normal``.

    The sum of four uniform random bytes (Irwin-Hall, n = 4) has zero mean and unit variance after scaling
    and is close to Gaussian (P(|x| < 1) = 0.668 instead of 0.683) but cut off beyond +-3.5 sigma; for noise on every
    pixel of every frame the speed matters more than the far tails.
    """
    n = int(np.prod(shape))
    raw = np.frombuffer(rng.bytes(4 * n), np.int8).reshape(4, n)
    s = raw.sum(axis=0, dtype=np.int16).astype(np.float32)
    s += 2.0  # each int8 uniform has mean -0.5
    s *= np.float32(1.0 / _IH4_STD)
    return s.reshape(shape)


class CameraEffects:
    """All degradations of one drone's camera, applied frame by frame with the drone's own generator."""

    def __init__(self, cfg: CameraEffectsConfig | None, rng: np.random.Generator) -> None:
        self.cfg = cfg or CameraEffectsConfig()
        self.rng = rng
        self.exposure = ExposureDrift(self.cfg, rng)
        self._vignette_maps: dict[tuple[int, int], np.ndarray] = {}

    def _vignette_map(self, h: int, w: int) -> np.ndarray:
        m = self._vignette_maps.get((h, w))
        if m is None:
            y = (np.arange(h, dtype=np.float32) - (h - 1) / 2) / max((h - 1) / 2, 1)
            x = (np.arange(w, dtype=np.float32) - (w - 1) / 2) / max((w - 1) / 2, 1)
            m = (1.0 - self.cfg.vignetting * (x[None, :] ** 2 + y[:, None] ** 2) / 2.0).astype(np.float32)[..., None]
            self._vignette_maps[(h, w)] = m
        return m

    def apply(self, rgb: np.ndarray, t_s: float) -> np.ndarray:
        """Exposure at time ``t_s`` and vignetting (one gain map), then read + shot noise; one pass, float32."""
        h, w = rgb.shape[:2]
        f = rgb.astype(np.float32)
        f *= self._vignette_map(h, w) * np.float32(self.exposure.gain_at(t_s))
        np.minimum(f, 255.0, out=f)  # the sensor saturates before noise is added
        c = self.cfg
        if c.read_noise_dn > 0 or c.shot_noise_gain > 0:
            sigma = f * np.float32(c.shot_noise_gain)
            sigma += np.float32(c.read_noise_dn**2)
            np.sqrt(sigma, out=sigma)
            sigma *= fast_normal(self.rng, f.shape)
            f += sigma
        f += 0.5
        np.clip(f, 0, 255, out=f)
        return f.astype(np.uint8)
