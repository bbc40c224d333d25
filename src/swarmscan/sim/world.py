"""The virtual world: a building with what makes real ones hard, ground, neighbours — as textured meshes.

Everything is built from axis-aligned boxes, each face a quad with its own UVs and texture. The
building's box faces get unique procedural textures (see :mod:`swarmscan.sim.textures`); trims
(pilasters, balcony slabs, railings, parapets, roof units) get seamless tiles. Textures are generated
lazily on first use (:meth:`World.texture_image`), so planning and evaluation never pay for them.

UV convention shared by both renderers: ``u`` runs left -> right across the image columns, ``v`` top ->
bottom across the rows (row 0 is the top of the surface as seen from outside).
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from swarmscan.errors import ConfigError
from swarmscan.geometry import Box3
from swarmscan.geometry.targets import DEFAULT_DICTIONARY, TargetPlacement, TargetSurvey
from swarmscan.sim import textures as tx

log = logging.getLogger(__name__)


@dataclass
class WorldConfig:
    """A building from box bounds plus the features that make real buildings hard for vision."""

    size_m: tuple[float, float, float] = (12.0, 8.0, 6.0)
    """Main building box x (length, along the front), y (width), z (height), metres."""
    origin_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """World position of the main box's front-left-bottom corner, metres."""
    seed: int = 0
    """Seed of every random choice (textures, neighbours); the same seed gives the same world."""
    floor_height_m: float = 3.0
    """Height of one upper floor, metres."""
    ground_floor_height_m: float = 3.2
    """Height of the distinct ground floor (stone, shop windows, door), metres; 0 for none."""
    window_width_m: float = 1.2
    """Window width, metres."""
    window_height_m: float = 1.5
    """Window height, metres."""
    window_sill_m: float = 0.9
    """Window sill height above its floor's base, metres."""
    window_spacing_m: float = 2.4
    """Centre-to-centre distance of window columns, metres."""
    pilasters: bool = True
    """Vertical protrusions (pilasters) on the front and back facades, between window columns."""
    pilaster_every: int = 2
    """A pilaster at every n-th gap between window columns."""
    pilaster_width_m: float = 0.5
    """Pilaster width along the facade, metres."""
    pilaster_depth_m: float = 0.25
    """How far a pilaster stands out of the wall, metres."""
    balconies: bool = True
    """Balconies (slab + railing) on the upper floors of the front facade."""
    balcony_every: int = 3
    """A balcony in front of every n-th window column (offset by floor)."""
    balcony_depth_m: float = 1.0
    """How far a balcony stands out of the wall, metres."""
    balcony_width_m: float = 2.0
    """Balcony width along the facade, metres."""
    parapet_height_m: float = 0.6
    """Roof parapet height above the roof, metres; 0 for none."""
    parapet_thickness_m: float = 0.25
    """Parapet wall thickness, metres."""
    roof_units: int = 2
    """Number of boxes (ventilation units) standing on the roof."""
    wing_size_m: tuple[float, float, float] | None = None
    """Optional second wing making an L-shaped footprint: x, y, z size, attached behind the main box's
    right end (x from size_x - wing_x to size_x, y from size_y to size_y + wing_y). None: no wing."""
    ground_size_m: float | None = None
    """Side of the square ground plane centred on the building, metres; None: max(60, 2.5 x longest side + 40)."""
    neighbours: bool = True
    """Place neighbouring buildings around (they occlude and add clutter, like a real street)."""
    neighbour_count: int = 3
    """How many neighbouring buildings."""
    neighbour_clearance_m: float = 12.0
    """Minimum free distance between the building and any neighbour, metres (drones fly in between)."""
    texels_per_m: float = 128.0
    """Facade texture density, texels per metre (128 gives ~2 texels/pixel at 5 m with 640x480, HFOV 90)."""
    max_texture_px: int = 4096
    """Largest texture side, texels; big facades get a lower density instead of a bigger image."""
    ground_texels_per_m: float = 32.0
    """Ground texture density, texels per metre."""
    sun_azimuth_deg: float = 240.0
    """Direction the sunlight comes FROM, CCW from +x, degrees (240: front-left)."""
    sun_elevation_deg: float = 50.0
    """Sun elevation above the horizon, degrees."""
    shadows: bool = True
    """Cast sun shadows (balconies, pilasters, neighbours): static, so they are real, stable image features."""
    targets: list = field(default_factory=list)
    """Surveyed targets fixed to the building: mappings ``{id, center_m, facing, size_m}`` (see
    :class:`swarmscan.geometry.targets.TargetPlacement`; ``center_m`` on the plate's face, which should stand a
    little proud of the wall). None by default: the paper's building has none."""
    target_survey_std_m: float = 0.01
    """How precisely the targets' corners were measured, each coordinate, metres: the survey handed to the center
    carries this noise (a total station gives ~1 cm)."""
    target_dictionary: str = DEFAULT_DICTIONARY
    """OpenCV predefined ArUco dictionary the targets' markers come from (their ids must be in it: DICT_4X4_50 has
    0-49, DICT_4X4_250 0-249; the smaller ones are the first markers of the larger)."""

    def __post_init__(self) -> None:
        self.size_m = tuple(float(v) for v in self.size_m)  # type: ignore[assignment]
        self.origin_m = tuple(float(v) for v in self.origin_m)  # type: ignore[assignment]
        if self.wing_size_m is not None:
            self.wing_size_m = tuple(float(v) for v in self.wing_size_m)  # type: ignore[assignment]
        self.validate()

    def validate(self) -> None:
        if len(self.size_m) != 3 or any(not (np.isfinite(v) and v > 0) for v in self.size_m):
            raise ConfigError(f"world size_m {self.size_m} must be three positive numbers of metres")
        if len(self.origin_m) != 3 or not all(np.isfinite(v) for v in self.origin_m):
            raise ConfigError(f"world origin_m {self.origin_m} must be three finite numbers")
        if self.wing_size_m is not None:
            w = self.wing_size_m
            if len(w) != 3 or any(not (v > 0) for v in w):
                raise ConfigError(f"wing_size_m {w} must be three positive numbers (or null)")
            if w[0] > self.size_m[0]:
                raise ConfigError(f"wing length {w[0]} m exceeds the building length {self.size_m[0]} m")
        if self.ground_size_m is not None and not self.ground_size_m > 0:
            raise ConfigError(f"world ground_size_m={self.ground_size_m} must be positive (or null for automatic)")
        for name in ("floor_height_m", "window_width_m", "window_height_m", "window_spacing_m", "texels_per_m",
                     "ground_texels_per_m"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"world {name}={getattr(self, name)} must be positive")
        for name in ("ground_floor_height_m", "parapet_height_m", "neighbour_clearance_m", "pilaster_depth_m",
                     "balcony_depth_m"):
            if getattr(self, name) < 0:
                raise ConfigError(f"world {name}={getattr(self, name)} must not be negative")
        if self.window_width_m >= self.window_spacing_m:
            raise ConfigError("window_width_m must be smaller than window_spacing_m")
        if self.max_texture_px < 64 or self.max_texture_px > 16384:
            raise ConfigError(f"max_texture_px {self.max_texture_px} must be in [64, 16384]")
        if self.neighbour_count < 0 or self.roof_units < 0:
            raise ConfigError("neighbour_count and roof_units must not be negative")
        if not (np.isfinite(self.target_survey_std_m) and self.target_survey_std_m >= 0):
            raise ConfigError(f"world target_survey_std_m={self.target_survey_std_m} must be >= 0")
        size = _aruco_dictionary_size(self.target_dictionary)
        if size is None:
            raise ConfigError(f"world target_dictionary {self.target_dictionary!r} is not an OpenCV ArUco dictionary "
                              "name such as DICT_4X4_50 or DICT_4X4_250")
        if any(not 0 <= t.id < size for t in self.target_placements()):
            raise ConfigError(f"world targets: ids must be in 0..{size - 1} for {self.target_dictionary}; use a larger "
                              "target_dictionary (e.g. DICT_4X4_250)")
        ids = [t.id for t in self.target_placements()]
        if len(set(ids)) != len(ids):
            raise ConfigError(f"world targets: marker ids must differ, got {ids}")

    def target_placements(self) -> list[TargetPlacement]:
        if not isinstance(self.targets, list | tuple):
            raise ConfigError(f"world targets must be a list of {{id, center_m, facing, size_m}}, got {self.targets!r}")
        return [t if isinstance(t, TargetPlacement) else TargetPlacement.from_dict(t) for t in self.targets]

    @staticmethod
    def from_dict(d: dict | None) -> WorldConfig:
        """Build from a mapping (e.g. a scenario's ``world:`` section); unknown keys are an error."""
        d = dict(d or {})
        known = {f.name for f in fields(WorldConfig)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ConfigError(f"unknown world option(s): {', '.join(unknown)} (known: {', '.join(sorted(known))})")
        for k in ("size_m", "origin_m", "wing_size_m"):
            if k in d and d[k] is not None:
                v = d[k]
                if isinstance(v, str):
                    from swarmscan.cli.common import parse_triple

                    v = parse_triple(v, k, positive=(k != "origin_m"))
                d[k] = tuple(float(x) for x in v)
        try:
            return WorldConfig(**d)
        except TypeError as exc:
            raise ConfigError(f"bad world configuration: {exc}") from None

    def to_dict(self) -> dict:
        d = asdict(self)
        for k in ("size_m", "origin_m", "wing_size_m"):
            if d[k] is not None:
                d[k] = [float(v) for v in d[k]]
        return d


@dataclass
class WorldPart:
    """One textured mesh of the world: flat-shaded triangles with per-vertex UVs."""

    name: str
    """Human-readable name, e.g. ``building/front``."""
    vertices: np.ndarray
    """(N, 3) float64 world coordinates, metres."""
    faces: np.ndarray
    """(M, 3) int32 vertex indices, counter-clockwise seen from outside."""
    uv: np.ndarray
    """(N, 2) float32 texture coordinates (u right, v down; may exceed [0, 1] for tiled textures)."""
    normals: np.ndarray
    """(N, 3) float32 outward unit normals (flat per quad)."""
    texture: str
    """Key of this part's texture in :attr:`World.texture_specs`."""
    is_building: bool
    """True for the building under reconstruction (part of :meth:`World.true_mesh`)."""

    def to_trimesh(self):
        import trimesh

        return trimesh.Trimesh(self.vertices, self.faces, process=False)


@dataclass
class World:
    """The scene: parts, their texture specs, the building's bounds and the light."""

    config: WorldConfig
    parts: list[WorldPart]
    texture_specs: dict[str, tx.TextureSpec]
    building_box: Box3
    """Bounds of the real building including protrusions, balconies, parapet and roof units."""
    sun_dir_world: np.ndarray
    """(3,) unit vector pointing TO the sun."""
    targets: list[TargetPlacement] = field(default_factory=list)
    """The surveyed targets fixed to the building (their true places)."""
    _images: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    def texture_image(self, key: str, keep: bool = True) -> np.ndarray:
        """(H, W, 3) uint8 image of texture ``key``, generated or read from the disk cache on first use.

        ``keep=False`` does not hold the image in memory afterwards (the GL renderer uploads and forgets:
        the paper-size world has ~75 Mtexels).
        """
        img = self._images.get(key)
        if img is None:
            img = tx.load_or_generate(self.texture_specs[key])
            if keep:
                self._images[key] = img
        return img

    def load_all_textures(self, keep: bool = False) -> None:
        """Generate (or find in the disk cache) every texture now, e.g. before timing renders."""
        import time

        t0 = time.perf_counter()
        for k in self.texture_specs:
            self.texture_image(k, keep=keep)
        log.info("world textures ready: %d images in %.2f s", len(self.texture_specs), time.perf_counter() - t0)

    def target_survey(self) -> TargetSurvey:
        """The targets' corners as a surveyor would hand them over: the true ones plus the measurement noise of
        ``config.target_survey_std_m`` (drawn from the world's seed)."""
        rng = np.random.default_rng([self.config.seed, 9173])
        std = self.config.target_survey_std_m
        return TargetSurvey({t.id: t.corners_m() + std * rng.standard_normal((4, 3)) for t in self.targets},
                            self.config.target_dictionary)

    def building_parts(self) -> list[WorldPart]:
        return [p for p in self.parts if p.is_building]

    def true_mesh(self):
        """The building alone as a trimesh (vertices merged), for evaluating reconstructions."""
        import trimesh

        meshes = [p.to_trimesh() for p in self.building_parts()]
        m = trimesh.util.concatenate(meshes)
        m.merge_vertices()
        return m

    def export_true_mesh(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        self.true_mesh().export(str(path))
        return path

    def scene_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """All parts concatenated: vertices (N,3), faces (M,3), uv (N,2), normals (N,3), part index per face (M,)."""
        vs, fs, uvs, ns, pid = [], [], [], [], []
        off = 0
        for i, p in enumerate(self.parts):
            vs.append(p.vertices)
            fs.append(p.faces + off)
            uvs.append(p.uv)
            ns.append(p.normals)
            pid.append(np.full(len(p.faces), i, np.int32))
            off += len(p.vertices)
        return (np.concatenate(vs), np.concatenate(fs).astype(np.int64), np.concatenate(uvs),
                np.concatenate(ns), np.concatenate(pid))


# ----------------------------------------------------------------------------------------------
# Box faces
# ----------------------------------------------------------------------------------------------

# For each face: outward normal name -> (top-left corner selector, u axis, v axis) where the corner
# selector picks min (0) or max (1) per coordinate; u is "right" and v "down" as seen from outside.
def _aruco_dictionary_size(name: str) -> int | None:
    """How many markers OpenCV's predefined ArUco dictionary ``name`` holds; None if there is no such dictionary."""
    import cv2

    if not name.startswith("DICT_") or not isinstance(getattr(cv2.aruco, name, None), int):
        return None
    return int(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name)).bytesList.shape[0])


_FACES = {
    "-y": ((0, 0, 1), (1, 0, 0), (0, 0, -1)),
    "+y": ((1, 1, 1), (-1, 0, 0), (0, 0, -1)),
    "-x": ((0, 1, 1), (0, -1, 0), (0, 0, -1)),
    "+x": ((1, 0, 1), (0, 1, 0), (0, 0, -1)),
    "+z": ((0, 1, 1), (1, 0, 0), (0, -1, 0)),
    "-z": ((0, 0, 0), (1, 0, 0), (0, 1, 0)),
}


def _face_quad(bmin, bmax, face: str):
    """Corners (4, 3) TL, TR, BR, BL, the face's (width, height) in metres and its outward normal."""
    sel, u, v = _FACES[face]
    bmin, bmax = np.asarray(bmin, float), np.asarray(bmax, float)
    size = bmax - bmin
    tl = np.where(np.asarray(sel) == 1, bmax, bmin)
    u, v = np.asarray(u, float), np.asarray(v, float)
    wu = float(np.abs(u) @ size)
    hv = float(np.abs(v) @ size)
    tr = tl + u * wu
    bl = tl + v * hv
    br = tr + v * hv
    n = np.cross(v, u)
    return np.stack([tl, tr, br, bl]), (wu, hv), n


class _Builder:
    def __init__(self, cfg: WorldConfig) -> None:
        self.cfg = cfg
        self.parts: list[WorldPart] = []
        self.specs: dict[str, tx.TextureSpec] = {}
        self.building_boxes: list[tuple[np.ndarray, np.ndarray]] = []

    def spec(self, key: str, spec: tx.TextureSpec) -> str:
        self.specs[key] = spec
        return key

    def quad(self, name, corners, uv4, normal, texture, is_building):
        uv = np.asarray(uv4, np.float32)
        n = np.tile(np.asarray(normal, np.float32), (4, 1))
        # TL, TR, BR, BL seen from outside is clockwise; emit counter-clockwise triangles (TL, BL, BR), (TL, BR, TR).
        faces = np.array([[0, 3, 2], [0, 2, 1]], np.int32)
        self.parts.append(WorldPart(name, np.asarray(corners, float), faces, uv, n, texture, is_building))

    def box(self, name, bmin, bmax, texture_for_face, is_building, skip=("-z",), tile_m=None):
        """Add a box's faces; ``texture_for_face(face, (w, h)) -> key``; tiled UVs in metres / tile_m."""
        if is_building:
            self.building_boxes.append((np.asarray(bmin, float), np.asarray(bmax, float)))
        for face in _FACES:
            if face in skip:
                continue
            corners, (w, h), n = _face_quad(bmin, bmax, face)
            if w <= 0 or h <= 0:
                continue
            key = texture_for_face(face, (w, h))
            spec = self.specs[key]
            if spec.tiled:
                su, sv = spec.size_m
                # Anchor tiles to world height so neighbouring trims line up.
                v0 = (-corners[0][2] / sv) if face != "+z" else 0.0
                uv = [(0, v0), (w / su, v0), (w / su, v0 + h / sv), (0, v0 + h / sv)]
            else:
                uv = [(0, 0), (1, 0), (1, 1), (0, 1)]
            self.quad(f"{name}/{face}", corners, uv, n, key, is_building)

    def tile(self, kind, seed, tile_m=(2.0, 1.5), **params) -> str:
        tpm = min(self.cfg.texels_per_m, 256.0)
        key = f"{kind}:{seed}:{tile_m}:{params}"
        if key not in self.specs:
            w = int(round(tile_m[0] * tpm))
            h = int(round(tile_m[1] * tpm))
            self.specs[key] = tx.TextureSpec(kind, w, h, tile_m, seed, True, tx.make_params(**params))
        return key

    def unique(self, key, kind, size_m, seed, tpm, **params) -> str:
        w_m, h_m = size_m
        scale = min(tpm, self.cfg.max_texture_px / max(w_m, h_m))
        if scale < tpm * 0.999:
            log.info("texture %s: %.0fx%.0f m at %.0f texels/m (capped by max_texture_px=%d; asked %.0f)",
                     key, w_m, h_m, scale, self.cfg.max_texture_px, tpm)
        w = max(8, int(round(w_m * scale)))
        h = max(8, int(round(h_m * scale)))
        return self.spec(key, tx.TextureSpec(kind, w, h, (w_m, h_m), seed, False, tx.make_params(**params)))


def build_world(cfg: WorldConfig | dict | None = None) -> World:
    """Build the world of ``cfg`` (geometry and texture specs; images come lazily)."""
    if cfg is None:
        cfg = WorldConfig()
    elif isinstance(cfg, dict):
        cfg = WorldConfig.from_dict(cfg)
    b = _Builder(cfg)
    rng = np.random.default_rng([cfg.seed, 7])
    o = np.asarray(cfg.origin_m, float)
    X, Y, Z = cfg.size_m
    palette = int(rng.integers(0, len(tx._BRICK_PALETTES)))
    frame = [(0.92, 0.92, 0.9), (0.30, 0.22, 0.15), (0.35, 0.37, 0.40)][int(rng.integers(0, 3))]
    facade_params = dict(
        ground_floor_m=cfg.ground_floor_height_m, floor_m=cfg.floor_height_m, window_w_m=cfg.window_width_m,
        window_h_m=cfg.window_height_m, window_sill_m=cfg.window_sill_m, window_spacing_m=cfg.window_spacing_m,
        frame_rgb=frame, palette=palette, band_rgb=tuple(round(float(c), 3) for c in rng.uniform(0.3, 0.6, 3)),
    )

    def add_block(name, bmin, bmax, seed_base, skip=("-z",), door_face="-y"):
        def tex(face, size):
            if face == "+z":
                return b.unique(f"{name}:roof", "roof", size, seed_base + 9, cfg.texels_per_m,
                                style=int(cfg.seed % 2))
            return b.unique(f"{name}:{face}", "facade", size, seed_base + list(_FACES).index(face),
                            cfg.texels_per_m, door=(face == door_face), wall_height_m=size[1], **facade_params)

        b.box(name, bmin, bmax, tex, True, skip=skip)

    seed0 = cfg.seed * 1000
    add_block("building", o, o + (X, Y, Z), seed0)
    wing_box = None
    if cfg.wing_size_m is not None:
        wx, wy, wz = cfg.wing_size_m
        wmin = o + (X - wx, Y, 0.0)
        wing_box = (wmin, wmin + (wx, wy, wz))
        # The wing's front wall is hidden inside the main box unless the wing is taller.
        wing_skip = ("-z",) if wz > Z + 1e-6 else ("-z", "-y")
        add_block("wing", wing_box[0], wing_box[1], seed0 + 100, skip=wing_skip, door_face="+y")

    brick_tile = b.tile("brick_tile", seed0 + 201, palette=palette, tone=0.9)
    concrete = b.tile("concrete_tile", seed0 + 202)
    railing = b.tile("railing_tile", seed0 + 203, tile_m=(2.0, 1.0))
    metal = b.tile("metal_tile", seed0 + 204, tile_m=(1.0, 1.0))

    # Pilasters on the front (y=0, standing out to y<0) and back facades, between window columns.
    cols = tx.window_columns_m(X, cfg.window_spacing_m, cfg.window_width_m)
    if cfg.pilasters and len(cols) >= 2 and cfg.pilaster_depth_m > 0:
        gaps = 0.5 * (cols[1:] + cols[:-1])
        pw, pd = cfg.pilaster_width_m, cfg.pilaster_depth_m
        for k, gx in enumerate(gaps):
            if (k + 1) % max(1, cfg.pilaster_every):
                continue
            b.box(f"pilaster_front_{k}", o + (gx - pw / 2, -pd, 0), o + (gx + pw / 2, 0, Z),
                  lambda f, s: brick_tile, True, skip=("-z", "+y"))
            bx = X - gx  # the back facade's own columns mirror the front's
            if wing_box is not None and bx + pw / 2 > X - cfg.wing_size_m[0]:
                continue
            b.box(f"pilaster_back_{k}", o + (bx - pw / 2, Y, 0), o + (bx + pw / 2, Y + pd, Z),
                  lambda f, s: brick_tile, True, skip=("-z", "-y"))

    # Balconies on the front's upper floors: a slab and a railing panel with two side panels.
    if cfg.balconies and len(cols) and cfg.balcony_depth_m > 0:
        bw, bd = cfg.balcony_width_m, cfg.balcony_depth_m
        for fi, zb in enumerate(tx.floor_bases_m(Z, cfg.ground_floor_height_m, cfg.floor_height_m,
                                                          cfg.window_sill_m + cfg.window_height_m + 0.2)):
            for ci, cx in enumerate(cols):
                if (ci + fi) % max(1, cfg.balcony_every):
                    continue
                x0, x1 = cx - bw / 2, cx + bw / 2
                tag = f"balcony_{fi}_{ci}"
                b.box(f"{tag}/slab", o + (x0, -bd, zb - 0.15), o + (x1, 0, zb), lambda f, s: concrete, True,
                      skip=("+y",))
                b.box(f"{tag}/rail", o + (x0, -bd, zb), o + (x1, -bd + 0.06, zb + 1.0), lambda f, s: railing, True,
                      skip=("-z",))
                for k, sx0 in enumerate((x0, x1 - 0.06)):
                    b.box(f"{tag}/side{k}", o + (sx0, -bd + 0.06, zb), o + (sx0 + 0.06, 0, zb + 1.0),
                          lambda f, s: railing, True, skip=("-z", "+y"))

    # Parapet around the roof(s).
    if cfg.parapet_height_m > 0:
        ph, pt = cfg.parapet_height_m, cfg.parapet_thickness_m

        def parapet(name, bmin, bmax, open_back_from_x=None):
            x0, y0, z0 = bmin
            x1, y1, _ = bmax
            segs = [((x0, y0), (x1, y0 + pt)), ((x0, y0 + pt), (x0 + pt, y1 - pt)), ((x1 - pt, y0 + pt), (x1, y1 - pt))]
            if open_back_from_x is None:
                segs.append(((x0, y1 - pt), (x1, y1)))
            else:
                segs.append(((x0, y1 - pt), (open_back_from_x, y1)))
            for i, ((ax, ay), (bx_, by)) in enumerate(segs):
                if bx_ - ax <= 0 or by - ay <= 0:
                    continue
                b.box(f"{name}_{i}", (ax, ay, z0), (bx_, by, z0 + ph), lambda f, s: brick_tile, True)

        main_max = o + (X, Y, Z)
        if wing_box is None:
            parapet("parapet", o + (0, 0, Z), main_max)
        else:
            wmin, wmax = wing_box
            open_x = wmin[0] if abs(wmax[2] - Z) < 1e-6 else None
            parapet("parapet", o + (0, 0, Z), main_max, open_back_from_x=open_x)
            wx0, wy0 = wmin[0], wmin[1]
            wx1, wy1, wz = wmax
            joined = open_x is not None  # same height: one roof, the parapet runs round the L
            y_start = wy0 - pt if joined else wy0
            segs = [((wx0, y_start), (wx0 + pt, wy1)), ((wx1 - pt, y_start), (wx1, wy1)),
                    ((wx0 + pt, wy1 - pt), (wx1 - pt, wy1))]
            if wz > Z + 1e-6:
                segs.append(((wx0 + pt, wy0), (wx1 - pt, wy0 + pt)))
            for i, ((ax, ay), (bx_, by)) in enumerate(segs):
                b.box(f"wing_parapet_{i}", (ax, ay, wz), (bx_, by, wz + ph), lambda f, s: brick_tile, True)

    # Roof units.
    for i in range(cfg.roof_units):
        ux, uy, uz = rng.uniform(0.8, 1.6), rng.uniform(0.6, 1.2), rng.uniform(0.5, 1.0)
        m = 1.0 + cfg.parapet_thickness_m
        if X - 2 * m <= ux or Y - 2 * m <= uy:
            break
        px = rng.uniform(o[0] + m, o[0] + X - m - ux)
        py = rng.uniform(o[1] + m, o[1] + Y - m - uy)
        b.box(f"roof_unit_{i}", (px, py, o[2] + Z), (px + ux, py + uy, o[2] + Z + uz), lambda f, s: metal, True)

    bmins = np.min([bb[0] for bb in b.building_boxes], axis=0)
    bmaxs = np.max([bb[1] for bb in b.building_boxes], axis=0)
    building_box = Box3(bmins, bmaxs)

    # Neighbours: plaster buildings on a ring around, outside the clearance, inside the ground.
    ground_m = cfg.ground_size_m if cfg.ground_size_m is not None else max(60.0, 2.5 * max(X, Y) + 40.0)
    half = ground_m / 2.0
    centre = building_box.center
    placed: list[tuple[np.ndarray, np.ndarray]] = []
    if cfg.neighbours:
        for _i in range(cfg.neighbour_count):
            for _attempt in range(40):
                nx, ny, nz = rng.uniform(6, 16), rng.uniform(6, 12), rng.uniform(5, 18)
                ang = rng.uniform(0, 2 * np.pi)
                reach = 0.5 * np.hypot(*building_box.size[:2]) + cfg.neighbour_clearance_m + 0.5 * np.hypot(nx, ny)
                r = rng.uniform(reach, reach + 10.0)
                c = centre[:2] + r * np.array([np.cos(ang), np.sin(ang)])
                nmin = np.array([c[0] - nx / 2, c[1] - ny / 2, o[2]])
                nmax = np.array([c[0] + nx / 2, c[1] + ny / 2, o[2] + nz])
                inside_ground = np.all(np.abs(nmin[:2] - centre[:2]) < half) and np.all(
                    np.abs(nmax[:2] - centre[:2]) < half)
                clear = Box3(building_box.min - cfg.neighbour_clearance_m, building_box.max + cfg.neighbour_clearance_m)
                overlaps_building = np.all(nmin[:2] < clear.max[:2]) and np.all(nmax[:2] > clear.min[:2])
                overlaps_other = any(np.all(nmin[:2] < q[1][:2] + 2) and np.all(nmax[:2] > q[0][:2] - 2)
                                     for q in placed)
                if inside_ground and not overlaps_building and not overlaps_other:
                    placed.append((nmin, nmax))
                    break
        for i, (nmin, nmax) in enumerate(placed):
            nseed = seed0 + 500 + 20 * i
            ntpm = min(cfg.texels_per_m, 64.0)

            def ntex(face, size, nseed=nseed, ntpm=ntpm, i=i):
                if face == "+z":
                    return b.unique(f"neighbour_{i}:roof", "roof", size, nseed + 9, ntpm, style=i % 2)
                return b.unique(f"neighbour_{i}:{face}", "plaster_facade", size, nseed + list(_FACES).index(face),
                                ntpm, ground_floor_m=3.2, floor_m=2.9, window_w_m=1.3, window_h_m=1.4,
                                window_sill_m=0.9, window_spacing_m=2.6, frame_rgb=(0.85, 0.85, 0.85),
                                door=(face == "-y"), wall_height_m=size[1], dirt=0.25)

            b.box(f"neighbour_{i}", nmin, nmax, ntex, False)

    # Ground: one quad under everything, asphalt apron around the building.
    gmin = np.array([centre[0] - half, centre[1] - half, o[2]])
    gmax = np.array([centre[0] + half, centre[1] + half, o[2]])
    margin = 6.0
    # Ground texture: u along +x from gmin.x, v along -y from gmax.y (the "+z" face convention).
    apron = (building_box.min[0] - margin - gmin[0], gmax[1] - (building_box.max[1] + margin),
             building_box.max[0] + margin - gmin[0], gmax[1] - (building_box.min[1] - margin))
    gkey = b.unique("ground", "ground", (ground_m, ground_m), seed0 + 300, cfg.ground_texels_per_m,
                    apron=tuple(round(float(a), 4) for a in apron))
    corners, _, n = _face_quad(gmin, gmax + (0, 0, 0), "+z")
    b.quad("ground", corners, [(0, 0), (1, 0), (1, 1), (0, 1)], n, gkey, False)

    targets = cfg.target_placements()
    for t in targets:
        plate = 1.0 + 2.0 * tx.TARGET_MARGIN
        px = int(round(192 * plate))  # 32 texels per cell of the 6 (4 x 4 and its black border)
        key = b.spec(f"target:{t.id}", tx.TextureSpec("target", px, px, (t.size_m * plate,) * 2, int(t.id), False,
                                                      tx.make_params(dictionary=cfg.target_dictionary)))
        b.quad(f"target/{t.id}", t.corners_m(plate), [(0, 0), (1, 0), (1, 1), (0, 1)], t.normal, key, False)

    az, el = np.radians(cfg.sun_azimuth_deg), np.radians(cfg.sun_elevation_deg)
    sun = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    log.debug("world: %d parts, %d textures, building box %s..%s", len(b.parts), len(b.specs),
              building_box.min, building_box.max)
    return World(cfg, b.parts, b.specs, building_box, sun, targets)
