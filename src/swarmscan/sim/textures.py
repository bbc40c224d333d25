"""Procedural textures from a seed: brick facades with windows, roofs, ground, neighbours, tiled trims.

Why procedural and unique: visual odometry and photogrammetry need high-frequency detail that does not
repeat (a tiled texture gives false matches). Each facade therefore gets its own image, drawn at a
texel density (``texels_per_m``) chosen so that a 640x480 camera with HFOV 90 deg at 5 m sees about two
texels per pixel. Small trims (pilasters, balcony slabs, railings) use seamless tiles.

Images are (H, W, 3) uint8 RGB; row 0 is the top of the surface as seen from outside (the face's
``v = 0``), column 0 its left edge. Generation is pure numpy + OpenCV and deterministic for a
:class:`TextureSpec`; results are cached as PNG under ``~/.cache/swarmscan/textures/<hash>.png``
(``SWARMSCAN_CACHE`` overrides the root), so a rerun does not pay again.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

TEXTURE_VERSION = 5
"""Bump when a generator changes, so stale cache files are not reused."""

BRICK_LEN_M = 0.25
"""Brick length incl. one mortar joint, metres."""
BRICK_COURSE_M = 0.075
"""Brick course height incl. one mortar joint, metres."""
MORTAR_M = 0.012
"""Mortar joint width, metres."""


@dataclass(frozen=True)
class TextureSpec:
    """Everything that determines one texture image; its hash names the cache file."""

    kind: str
    """Generator name: facade, roof, ground, plaster_facade, brick_tile, concrete_tile, railing_tile, metal_tile."""
    width_px: int
    """Image width, texels."""
    height_px: int
    """Image height, texels."""
    size_m: tuple[float, float]
    """Extent covered by the whole image (u, v) in metres (for tiles: the tile size)."""
    seed: int
    """Random seed of this texture."""
    tiled: bool = False
    """True for seamless tiles sampled with repeat wrap; False for unique images sampled with clamp."""
    params: tuple = field(default=())
    """Extra generator parameters as sorted (key, value) pairs (hashable, JSON-friendly)."""

    def param(self, key: str, default=None):
        for k, v in self.params:
            if k == key:
                return v
        return default

    def cache_key(self) -> str:
        d = {"v": TEXTURE_VERSION, "kind": self.kind, "w": self.width_px, "h": self.height_px,
             "size": [round(float(s), 6) for s in self.size_m], "seed": int(self.seed), "tiled": self.tiled,
             "params": [[k, v] for k, v in self.params]}
        return hashlib.sha1(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:20]


def make_params(**kw) -> tuple:
    """Hashable params tuple for :class:`TextureSpec` (lists become tuples)."""
    out = []
    for k in sorted(kw):
        v = kw[k]
        if isinstance(v, list | tuple):
            v = tuple(tuple(x) if isinstance(x, list | tuple) else x for x in v)
        out.append((k, v))
    return tuple(out)


def cache_dir() -> Path:
    root = os.environ.get("SWARMSCAN_CACHE")
    base = Path(root) if root else Path.home() / ".cache" / "swarmscan"
    return base / "textures"


def load_or_generate(spec: TextureSpec, use_cache: bool = True) -> np.ndarray:
    """The texture image (H, W, 3) uint8 of ``spec``, from the disk cache or freshly generated."""
    import cv2

    path = cache_dir() / f"{spec.cache_key()}.png"
    if use_cache and path.exists():
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is not None and img.shape[:2] == (spec.height_px, spec.width_px):
            return np.ascontiguousarray(img[:, :, ::-1])
        log.warning("texture cache file %s unreadable or wrong size; regenerating", path)
    t0 = time.perf_counter()
    img = generate(spec)
    log.debug("generated %s texture %dx%d in %.2f s", spec.kind, spec.width_px, spec.height_px,
              time.perf_counter() - t0)
    if use_cache:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp.png")
            cv2.imwrite(str(tmp), img[:, :, ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 0])
            os.replace(tmp, path)
        except OSError as exc:  # a read-only cache must not stop rendering
            log.warning("cannot write texture cache %s: %s", path, exc)
    return img


def generate(spec: TextureSpec) -> np.ndarray:
    """Generate the image of ``spec`` (no cache)."""
    gen = _GENERATORS.get(spec.kind)
    if gen is None:
        from swarmscan.errors import ConfigError

        raise ConfigError(f"unknown texture kind '{spec.kind}' (known: {', '.join(sorted(_GENERATORS))})")
    rng = np.random.default_rng([spec.seed, TEXTURE_VERSION, _kind_id(spec.kind)])
    img = gen(spec, rng)
    return np.clip(img * 255.0 + 0.5, 0, 255).astype(np.uint8)


def _kind_id(kind: str) -> int:
    return int(hashlib.md5(kind.encode()).hexdigest()[:8], 16)


# ----------------------------------------------------------------------------------------------
# Layout shared with the world builder (windows and pilasters must agree with the geometry).
# ----------------------------------------------------------------------------------------------


def window_columns_m(width_m: float, spacing_m: float, window_width_m: float) -> np.ndarray:
    """Centres (n,) of window columns along a facade of ``width_m``, centred, at least 0.6 m from the edges."""
    if spacing_m <= 0 or width_m < window_width_m + 1.2:
        return np.zeros(0)
    n = int((width_m - 1.2 - window_width_m) // spacing_m) + 1
    n = max(n, 0)
    span = (n - 1) * spacing_m
    start = (width_m - span) / 2.0
    return start + spacing_m * np.arange(n)


def floor_bases_m(height_m: float, ground_floor_m: float, floor_m: float, top_needed_m: float = 2.6) -> np.ndarray:
    """Heights (n,) above ground of the upper floors' bases (the ground floor is drawn separately).

    A floor counts when its windows fit below the wall top: ``top_needed_m`` (sill + window + lintel).
    """
    if floor_m <= 0:
        return np.zeros(0)
    bases = []
    z = ground_floor_m
    while z + min(floor_m, top_needed_m) <= height_m + 1e-6:
        bases.append(z)
        z += floor_m
    return np.asarray(bases)


# ----------------------------------------------------------------------------------------------
# Noise helpers
# ----------------------------------------------------------------------------------------------


def _smooth_noise(rng: np.random.Generator, h: int, w: int, cell_px: float) -> np.ndarray:
    """Value noise (h, w) in about [-1, 1] with feature size ``cell_px`` (bicubic upsampled random grid)."""
    import cv2

    gh = max(2, int(np.ceil(h / cell_px)) + 2)
    gw = max(2, int(np.ceil(w / cell_px)) + 2)
    grid = rng.standard_normal((gh, gw)).astype(np.float32)
    big = cv2.resize(grid, (int(gw * cell_px), int(gh * cell_px)), interpolation=cv2.INTER_CUBIC)
    return big[:h, :w] * 0.7


def _fractal(rng: np.random.Generator, h: int, w: int, cells_px: list[float], weights: list[float]) -> np.ndarray:
    out = np.zeros((h, w), np.float32)
    for c, wt in zip(cells_px, weights, strict=True):
        out += wt * _smooth_noise(rng, h, w, max(c, 1.0))
    return out


def _periodic_noise(rng: np.random.Generator, h: int, w: int, sigma_px: float) -> np.ndarray:
    """Seamlessly tileable noise (h, w), unit std, feature size ``sigma_px`` (FFT low-pass of white noise)."""
    white = rng.standard_normal((h, w))
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.rfftfreq(w)[None, :]
    g = np.exp(-2.0 * (np.pi * sigma_px) ** 2 * (fx**2 + fy**2))
    out = np.fft.irfft2(np.fft.rfft2(white) * g, s=(h, w))
    s = out.std()
    return (out / s if s > 0 else out).astype(np.float32)


def _grain(rng: np.random.Generator, h: int, w: int, amp: float) -> np.ndarray:
    """Per-texel luminance grain (h, w, 1): the high-frequency detail corner detectors need."""
    g = rng.standard_normal((h, w, 1), dtype=np.float32)
    g *= np.float32(amp)
    g += np.float32(1.0)
    return g


def _coords(spec: TextureSpec) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Texel-centre coordinates in metres: x (W,) left->right, z_top (H,) top->bottom; and texels per metre."""
    su, sv = spec.size_m
    tpu = spec.width_px / su
    tpv = spec.height_px / sv
    x = ((np.arange(spec.width_px) + 0.5) / tpu).astype(np.float32)
    z = ((np.arange(spec.height_px) + 0.5) / tpv).astype(np.float32)
    return x, z, tpu, tpv


# ----------------------------------------------------------------------------------------------
# Materials
# ----------------------------------------------------------------------------------------------

_BRICK_PALETTES = [
    (0.56, 0.27, 0.19),  # red
    (0.72, 0.58, 0.40),  # yellow
    (0.47, 0.31, 0.23),  # brown
    (0.62, 0.40, 0.30),  # salmon
]


def _bricks(rng, x, z, base_rgb, var=0.13, period_x_bricks: int | None = None,
            period_courses: int | None = None) -> np.ndarray:
    """Running-bond bricks with mortar and per-brick colour variation: (H, W, 3) float32.

    Drawn course by course (a course is a band of rows whose bricks depend on x only), which avoids a
    per-texel gather and keeps a 4096 x 2048 facade well under a second.
    """
    H, W = len(z), len(x)
    course = np.floor(z / BRICK_COURSE_M).astype(np.int64)
    in_bed = (z % BRICK_COURSE_M) < MORTAR_M
    nb = int(np.floor((x[-1] + BRICK_LEN_M) / BRICK_LEN_M)) + 2 if period_x_bricks is None else period_x_bricks
    nc = int(course.max()) + 2 if period_courses is None else period_courses
    base = np.asarray(base_rgb, np.float32)
    lum = rng.normal(1.0, var, (nc, nb, 1)).astype(np.float32)
    hue = rng.normal(0.0, 0.015, (nc, nb, 3)).astype(np.float32)
    burnt = rng.random((nc, nb, 1)) < 0.06
    lum = np.where(burnt, lum * 0.6, lum)
    table = np.clip(base[None, None, :] * lum + hue, 0.02, 1.0).astype(np.float32)
    mortar = np.float32([0.70, 0.68, 0.63])
    brick_idx, joints = [], []
    for parity in (0, 1):
        xs = x + parity * (BRICK_LEN_M / 2.0)
        brick_idx.append(np.floor(xs / BRICK_LEN_M).astype(np.int64) % nb)
        joints.append((xs % BRICK_LEN_M) < MORTAR_M)
    img = np.empty((H, W, 3), np.float32)
    starts = np.flatnonzero(np.diff(course, prepend=course[0] - 1))
    ends = np.append(starts[1:], H)
    for r0, r1 in zip(starts, ends, strict=True):
        c = int(course[r0])
        par = c % 2
        row = table[c % nc, brick_idx[par]]
        row[joints[par]] = mortar
        img[r0:r1] = row[None]
    img[in_bed] = mortar
    return img


def _stone_blocks(rng, x, z, base_rgb, block_w=0.6, block_h=0.3, groove=0.02) -> np.ndarray:
    course = np.floor(z / block_h).astype(np.int64)
    off = (course % 2) * (block_w / 2.0)
    xs = x[None, :] + off[:, None]
    bi = np.floor(xs / block_w).astype(np.int64)
    nc, nb = int(course.max()) + 2, int(bi.max()) + 2
    lum = rng.normal(1.0, 0.06, (nc, nb, 1)).astype(np.float32)
    table = np.asarray(base_rgb, np.float32)[None, None, :] * lum
    img = table[course[:, None], bi]
    g = ((z % block_h) < groove)[:, None] | ((xs % block_w) < groove)
    return np.where(g[:, :, None], img * 0.55, img).astype(np.float32)


def _paint_rect(img, x, z, x0, x1, z0, z1):
    """Index slices of the texel rectangle [x0, x1) x [z0, z1) in metres (z from the top)."""
    c0, c1 = np.searchsorted(x, x0), np.searchsorted(x, x1)
    r0, r1 = np.searchsorted(z, z0), np.searchsorted(z, z1)
    return slice(r0, r1), slice(c0, c1)


def _draw_window(img, rng, x, z, cx, ztop, ww, wh, frame_rgb, tpm, shop=False, blob_field=None):
    """One window whose top edge is ``ztop`` metres below the top of the texture, centred at ``cx``."""
    h, w = img.shape[:2]
    fw = 0.07
    # Lintel and sill (light stone), reveal shadow.
    rs, cs = _paint_rect(img, x, z, cx - ww / 2 - 0.08, cx + ww / 2 + 0.08, ztop - 0.12, ztop)
    img[rs, cs] = np.float32([0.78, 0.76, 0.70]) * rng.uniform(0.9, 1.05)
    rs, cs = _paint_rect(img, x, z, cx - ww / 2 - 0.06, cx + ww / 2 + 0.06, ztop + wh, ztop + wh + 0.06)
    img[rs, cs] = np.float32([0.82, 0.80, 0.76]) * rng.uniform(0.9, 1.05)
    rs, cs = _paint_rect(img, x, z, cx - ww / 2, cx + ww / 2, ztop, ztop + wh)
    if rs.stop - rs.start < 3 or cs.stop - cs.start < 3:
        return
    hh, wwp = rs.stop - rs.start, cs.stop - cs.start
    # Glass: sky reflection gradient + a diagonal highlight + dark interior with blobs.
    vv = np.linspace(0, 1, hh, dtype=np.float32)[:, None]
    uu = np.linspace(0, 1, wwp, dtype=np.float32)[None, :]
    sky = np.float32([0.55, 0.65, 0.78]) * rng.uniform(0.7, 1.1)
    interior = np.float32(rng.uniform(0.05, 0.2, 3))
    refl = rng.uniform(0.25, 0.75)
    glass = (refl * (1.0 - 0.5 * vv))[..., None] * sky + (1 - refl) * interior
    ang, pos = rng.uniform(0.5, 1.5), rng.uniform(-0.3, 1.0)
    streak = np.exp(-(((uu + ang * vv) - pos) / 0.08) ** 2)
    glass = glass + (0.35 * rng.uniform(0.3, 1.0) * streak)[..., None]
    if blob_field is not None:
        blobs = blob_field[rs, cs]
    else:
        blobs = _smooth_noise(rng, hh, wwp, max(2.0, 0.15 * tpm))
    glass = glass * (1.0 + 0.25 * blobs[..., None] * (1 - refl))
    # Curtains or blinds behind the glass, different per window.
    r = rng.random()
    if r < 0.45:
        cur = np.float32(rng.uniform(0.3, 0.95, 3))
        folds = 0.8 + 0.2 * np.sin(2 * np.pi * (np.arange(wwp) / tpm) / rng.uniform(0.06, 0.12))
        cover = rng.uniform(0.2, 0.5)
        mask = (uu < cover) | (uu > 1 - cover * rng.uniform(0.5, 1.2))
        curtain = cur * folds[None, :, None].astype(np.float32) * np.ones((hh, 1, 1), np.float32)
        glass = np.where(mask[..., None], 0.35 * glass + 0.65 * curtain, glass)
    elif r < 0.65:
        stripes = (np.floor(np.arange(hh) / tpm / 0.04) % 2)[:, None, None].astype(np.float32)
        blind = np.float32(rng.uniform(0.6, 0.9, 3))
        depth = rng.uniform(0.3, 1.0)
        mask = vv[..., None] < depth
        glass = np.where(mask, 0.3 * glass + 0.7 * blind * (0.85 + 0.15 * stripes), glass)
    img[rs, cs] = glass.astype(np.float32)
    # Frame and mullions.
    fcol = np.asarray(frame_rgb, np.float32) * rng.uniform(0.9, 1.05)
    fpx = max(1, int(round(fw * tpm)))
    sub = img[rs, cs]
    sub[:fpx] = fcol
    sub[-fpx:] = fcol
    sub[:, :fpx] = fcol
    sub[:, -fpx:] = fcol
    kind = rng.integers(0, 4) if not shop else 1
    mp = max(1, fpx // 2 + 1)
    if kind in (1, 3):
        c = wwp // 2
        sub[:, c - mp // 2:c - mp // 2 + mp] = fcol
    if kind in (2, 3):
        r_ = int(hh * rng.uniform(0.25, 0.4))
        sub[r_:r_ + mp] = fcol
    # Shadow of the reveal on the glass's top and left edges (the window sits back in the wall).
    sh = max(1, int(0.06 * tpm))
    sub[fpx:fpx + sh, fpx:-fpx] *= 0.55
    sub[fpx:-fpx, fpx:fpx + sh] *= 0.7


def _weathering(rng, img, x, z, tpm, windows: list[tuple[float, float, float]], strength=0.35):
    """Dirt streaks running down from the roof edge and from window sills, and splash dirt at the bottom.

    Dirt is a low-frequency signal: it is computed at half resolution and upsampled, then applied once.
    """
    import cv2

    h, w = img.shape[:2]
    xs, zs, tps = x[::2], z[::2], tpm / 2.0
    hs, ws = len(zs), len(xs)
    col = np.clip(_smooth_noise(rng, 1, ws, max(2.0, 0.3 * tps))[0] * 1.4 + 0.3, 0, None) ** 2
    col = col + 0.5 * np.clip(_smooth_noise(rng, 1, ws, max(2.0, 0.05 * tps))[0], 0, None)
    dirt = np.exp(-zs / rng.uniform(0.6, 1.5))[:, None] * col[None, :] * 0.5
    for cx, zsill, ww in windows:
        c0, c1 = np.searchsorted(xs, cx - ww / 2), np.searchsorted(xs, cx + ww / 2)
        r0 = np.searchsorted(zs, zsill)
        if c1 <= c0 or r0 >= hs:
            continue
        d = zs[r0:] - zsill
        streak = np.clip(_smooth_noise(rng, 1, c1 - c0, max(2.0, 0.04 * tps))[0] + 0.2, 0, None)
        dirt[r0:, c0:c1] += np.exp(-d / rng.uniform(0.4, 1.2))[:, None] * streak[None, :] * 0.5
    zb = zs[-1] - zs
    dirt += (np.exp(-zb / 0.4)[:, None] * (0.5 + 0.5 * np.abs(_smooth_noise(rng, hs, ws, max(2.0, 0.1 * tps)))))
    blotch = _fractal(rng, hs, ws, [2.0 * tps, 0.5 * tps], [0.6, 0.4])
    factor = ((1.0 - strength * np.clip(dirt, 0, 1.5)) * (1.0 + 0.08 * blotch)).astype(np.float32)
    factor = cv2.resize(factor, (w, h), interpolation=cv2.INTER_LINEAR)
    img *= factor[..., None]


def _gen_facade(spec: TextureSpec, rng: np.random.Generator) -> np.ndarray:
    x, z, tpu, tpv = _coords(spec)
    tpm = 0.5 * (tpu + tpv)
    width_m, height_m = spec.size_m
    plaster = spec.kind == "plaster_facade"
    if plaster:
        base = np.float32(rng.uniform(0.55, 0.9, 3))
        img = np.ones((len(z), len(x), 3), np.float32) * base
        img *= (1.0 + 0.06 * _fractal(rng, len(z), len(x), [0.05 * tpm, 0.3 * tpm], [0.5, 0.5]))[..., None]
    else:
        pal = _BRICK_PALETTES[int(spec.param("palette", 0)) % len(_BRICK_PALETTES)]
        img = _bricks(rng, x, z, pal)
    gf_m = float(spec.param("ground_floor_m", 3.5))
    floor_m = float(spec.param("floor_m", 3.0))
    ww = float(spec.param("window_w_m", 1.2))
    wh = float(spec.param("window_h_m", 1.5))
    sill_m = float(spec.param("window_sill_m", 0.9))
    spacing = float(spec.param("window_spacing_m", 2.4))
    frame = tuple(spec.param("frame_rgb", (0.92, 0.92, 0.9)))
    door = bool(spec.param("door", False))
    zoff = float(spec.param("top_offset_m", 0.0))  # the texture's top is this far below the wall top
    wall_h = float(spec.param("wall_height_m", height_m))
    cols = window_columns_m(width_m, spacing, ww)
    windows: list[tuple[float, float, float]] = []
    blobs = _smooth_noise(rng, len(z), len(x), max(2.0, 0.15 * tpm))  # what is seen through the glass
    # Ground floor: stone blocks, plinth, shop windows and (front) a door.
    if gf_m > 0:
        z_gf_top = wall_h - gf_m - zoff
        r0 = np.searchsorted(z, z_gf_top)
        if r0 < len(z):
            stone = np.float32(rng.uniform(0.6, 0.8) * np.array([1.0, 0.96, 0.88]))
            img[r0:] = _stone_blocks(rng, x, z[r0:] - z_gf_top, stone)
            band = _paint_rect(img, x, z, 0, width_m, z_gf_top, z_gf_top + 0.25)
            band_rgb = spec.param("band_rgb", None)
            img[band] = np.float32(band_rgb if band_rgb is not None else rng.uniform(0.3, 0.6, 3))
            rs, _ = _paint_rect(img, x, z, 0, width_m, wall_h - zoff - 0.4, wall_h - zoff + 1)
            img[rs] = img[rs] * 0.55
            door_col = len(cols) // 2 if door else -1
            for i, cx in enumerate(cols):
                if i == door_col:
                    rs, cs = _paint_rect(img, x, z, cx - 0.6, cx + 0.6, wall_h - zoff - 2.3, wall_h - zoff)
                    img[rs, cs] = np.float32([0.25, 0.15, 0.08]) * (1 + 0.1 * _grain(rng, rs.stop - rs.start,
                                                                                        cs.stop - cs.start, 1.0))
                    continue
                top = z_gf_top + 0.45
                sh = max(0.5, gf_m - 0.45 - 0.6)
                _draw_window(img, rng, x, z, cx, top, min(spacing - 0.4, ww * 1.5), sh, frame, tpm, shop=True,
                             blob_field=blobs)
    # Upper floors.
    for zb in floor_bases_m(wall_h, gf_m, floor_m, sill_m + wh + 0.2):
        ztop_world = zb + sill_m + wh
        ztop = wall_h - ztop_world - zoff
        for cx in cols:
            if rng.random() < float(spec.param("blank_prob", 0.05)):
                continue
            w_i = ww * rng.uniform(0.97, 1.03)
            _draw_window(img, rng, x, z, cx, ztop, w_i, wh, frame, tpm, blob_field=blobs)
            windows.append((cx, ztop + wh + 0.06, w_i))
    _weathering(rng, img, x, z, tpm, windows, strength=float(spec.param("dirt", 0.35)))
    img *= _grain(rng, len(z), len(x), 0.05)
    return img


def _gen_roof(spec: TextureSpec, rng: np.random.Generator) -> np.ndarray:
    x, z, tpu, tpv = _coords(spec)
    tpm = 0.5 * (tpu + tpv)
    h, w = len(z), len(x)
    if int(spec.param("style", 0)) % 2 == 0:  # gravel
        base = np.float32([0.52, 0.50, 0.47]) * rng.uniform(0.8, 1.1)
        img = np.ones((h, w, 3), np.float32) * base
        stones = rng.standard_normal((h, w)).astype(np.float32)
        import cv2

        stones = cv2.GaussianBlur(stones, (0, 0), 0.8)
        img *= (1.0 + 0.35 * stones)[..., None]
        img *= (1.0 + 0.12 * rng.standard_normal((h, w, 3))).astype(np.float32)
    else:  # bitumen membrane with seams
        base = np.float32([0.30, 0.30, 0.32]) * rng.uniform(0.8, 1.2)
        img = np.ones((h, w, 3), np.float32) * base
        seams = ((x % 1.0) < 0.05)[None, :]
        img = np.where(seams[..., None], img * 1.3, img)
        img *= _grain(rng, h, w, 0.12)
    damp = _fractal(rng, h, w, [1.5 * tpm, 0.4 * tpm], [0.7, 0.3])
    img *= (1.0 - 0.25 * np.clip(damp, 0, 1))[..., None]
    return img


def _gen_ground(spec: TextureSpec, rng: np.random.Generator) -> np.ndarray:
    """Asphalt apron around the building (params ``apron``: x0, z0, x1, z1 in metres) and grass beyond."""
    x, z, tpu, tpv = _coords(spec)
    tpm = 0.5 * (tpu + tpv)
    h, w = len(z), len(x)
    x0, z0, x1, z1 = spec.param("apron", (0.0, 0.0, 0.0, 0.0))
    dx = np.maximum(np.maximum(x0 - x, x - x1), 0)[None, :]
    dz = np.maximum(np.maximum(z0 - z, z - z1), 0)[:, None]
    dist = np.sqrt(dx * dx + dz * dz)
    inside = dist <= 0
    fine = rng.standard_normal((h, w), dtype=np.float32)
    coarse = _fractal(rng, h, w, [0.3 * tpm, 2 * tpm], [0.5, 0.5])
    # Asphalt: luminance only, fine grain and a few cracks.
    lum = 0.27 * (1.0 + 0.25 * fine) * (1.0 + 0.1 * coarse)
    crack = np.abs(_smooth_noise(rng, h, w, max(3.0, 1.5 * tpm))) < 0.015
    lum[crack] *= 0.5
    # Grass: green with the same fine grain (decorrelated by a shift) and brownish dry patches.
    gvar = coarse + 0.3 * _smooth_noise(rng, h, w, max(2.0, 6 * tpm))
    gl = (1.0 + 0.3 * np.roll(fine, (7, 13), axis=(0, 1))) * (1.0 + 0.25 * gvar)
    dry = np.clip(gvar - 0.3, 0.0, None)
    img = np.empty((h, w, 3), np.float32)
    for c, (g, d) in enumerate(zip((0.30, 0.45, 0.18), (0.25, 0.12, 0.05), strict=True)):
        img[:, :, c] = np.where(inside, lum, g * gl + d * dry)
    kerb = (dist > 0) & (dist < 0.2)
    img[kerb] = np.float32([0.62, 0.61, 0.58])
    # Painted parking lines on the apron's front part.
    lines = (((x - x0) % 2.5) < 0.12)[None, :] & ((z > z1 - 5.0) & (z < z1 - 0.5))[:, None] & inside
    img[lines] = np.float32([0.85, 0.85, 0.8])
    return img


def _tile_coords(spec: TextureSpec):
    x, z, tpu, tpv = _coords(spec)
    return x, z, 0.5 * (tpu + tpv)


def _gen_brick_tile(spec: TextureSpec, rng: np.random.Generator) -> np.ndarray:
    x, z, tpm = _tile_coords(spec)
    su, sv = spec.size_m
    pal = _BRICK_PALETTES[int(spec.param("palette", 0)) % len(_BRICK_PALETTES)]
    img = _bricks(rng, x, z, np.asarray(pal) * float(spec.param("tone", 1.0)),
                  period_x_bricks=int(round(su / BRICK_LEN_M)), period_courses=int(round(sv / BRICK_COURSE_M)))
    img *= (1.0 + 0.08 * _periodic_noise(rng, len(z), len(x), 0.3 * tpm))[..., None]
    img *= _grain(rng, len(z), len(x), 0.05)
    return img


def _gen_concrete_tile(spec: TextureSpec, rng: np.random.Generator) -> np.ndarray:
    x, z, tpm = _tile_coords(spec)
    h, w = len(z), len(x)
    base = np.float32([0.66, 0.65, 0.62]) * float(spec.param("tone", 1.0))
    n = 0.10 * _periodic_noise(rng, h, w, 0.2 * tpm) + 0.06 * _periodic_noise(rng, h, w, 0.02 * tpm)
    img = base * (1.0 + n)[..., None]
    pores = rng.random((h, w)) < 0.01
    img[pores] *= 0.5
    return img * _grain(rng, h, w, 0.06)


def _gen_railing_tile(spec: TextureSpec, rng: np.random.Generator) -> np.ndarray:
    """Balcony railing panel: dark vertical bars in front of a lighter glass/panel background."""
    x, z, tpm = _tile_coords(spec)
    h, w = len(z), len(x)
    panel = np.float32(rng.uniform(0.4, 0.8, 3))
    img = np.ones((h, w, 3), np.float32) * panel * (1.0 + 0.08 * _periodic_noise(rng, h, w, 0.1 * tpm))[..., None]
    su, sv = spec.size_m
    pitch = su / max(1, round(su / 0.12))  # a whole number of bars per tile, so the tile wraps
    rail = sv / max(1, round(sv / 1.0))
    bars = ((x % pitch) < 0.025)[None, :] | ((z % rail) < 0.05)[:, None]
    img = np.where(bars[..., None], np.float32([0.15, 0.15, 0.17]), img)
    return img * _grain(rng, h, w, 0.05)


def _gen_metal_tile(spec: TextureSpec, rng: np.random.Generator) -> np.ndarray:
    x, z, tpm = _tile_coords(spec)
    h, w = len(z), len(x)
    img = np.ones((h, w, 3), np.float32) * np.float32([0.62, 0.64, 0.66])
    ribs = ((x % 0.1) < 0.02)[None, :]
    img = np.where(ribs[..., None], img * 0.7, img)
    img *= (1.0 + 0.1 * _periodic_noise(rng, h, w, 0.15 * tpm))[..., None]
    return img * _grain(rng, h, w, 0.05)


TARGET_MARGIN = 0.25
"""White margin of a target's plate on each side, relative to the marker's side (ArUco needs a quiet zone)."""


def _gen_target(spec: TextureSpec, rng: np.random.Generator) -> np.ndarray:
    """A surveyed target's plate: an OpenCV ArUco marker (id = the spec's seed) on matt white, edge to edge."""
    import cv2

    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, str(spec.param("dictionary"))))
    side = spec.width_px
    marker_px = int(round(side / (1.0 + 2.0 * TARGET_MARGIN)))
    marker = cv2.aruco.generateImageMarker(dictionary, int(spec.seed), marker_px, borderBits=1)
    plate = np.full((spec.height_px, spec.width_px), 255, np.uint8)
    o = (side - marker_px) // 2
    plate[o:o + marker_px, o:o + marker_px] = marker
    img = np.where(plate[..., None] > 127, 0.88, 0.06) * np.ones(3)
    return img * _grain(rng, spec.height_px, spec.width_px, 0.02)


_GENERATORS = {
    "target": _gen_target,
    "facade": _gen_facade,
    "plaster_facade": _gen_facade,
    "roof": _gen_roof,
    "ground": _gen_ground,
    "brick_tile": _gen_brick_tile,
    "concrete_tile": _gen_concrete_tile,
    "railing_tile": _gen_railing_tile,
    "metal_tile": _gen_metal_tile,
}
