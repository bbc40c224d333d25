"""OpenGL renderer: moderngl on a standalone EGL context (Mesa llvmpipe works, no GPU or display needed).

Exact pinhole projection from the intrinsics (principal point included), an exact float z-depth pass
written by the fragment shader (perspective-correct interpolation of camera-frame z), mipmapped,
trilinearly filtered textures (without mipmaps bricks alias into moire and false corners; anisotropic
filtering is an option, see :func:`make_renderer` for why not the default), a sky
gradient and one directional light. The context, the textures and the per-size framebuffers are made
once and kept, so one instance serves many drones and cameras rendering one after another.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from swarmscan.errors import DependencyMissingError, RenderError
from swarmscan.geometry import CameraIntrinsics, Pose
from swarmscan.sim.render import base

log = logging.getLogger(__name__)

DEBIAN_PACKAGES = "libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri"

_VERTEX = """
#version 330
uniform mat4 T_cam_world;
uniform mat4 P;
in vec3 in_pos;
in vec3 in_normal;
in vec2 in_uv;
out vec2 v_uv;
out vec3 v_normal;
out vec3 v_world;
out float v_zcam;
void main() {
    vec4 pc = T_cam_world * vec4(in_pos, 1.0);
    v_uv = in_uv;
    v_world = in_pos;
    v_normal = in_normal;
    v_zcam = pc.z;
    gl_Position = P * pc;
}
"""

_FRAGMENT = """
#version 330
uniform sampler2D tex;
uniform sampler2DShadow shadow_map;
uniform mat4 L_world;
uniform float use_shadows;
uniform float shadow_offset_m;
uniform float shadow_bias;
uniform vec3 sun_dir;
uniform float ambient;
uniform float diffuse;
in vec2 v_uv;
in vec3 v_normal;
in vec3 v_world;
in float v_zcam;
layout(location = 0) out vec4 out_rgb;
layout(location = 1) out float out_depth;
void main() {
    vec3 albedo = texture(tex, v_uv).rgb;
    vec3 n = normalize(v_normal);
    float ndl = max(dot(n, sun_dir), 0.0);
    float lit = 1.0;
    if (use_shadows > 0.5 && ndl > 0.0) {
        // Normal-offset lookup in the sun's orthographic depth map; 2x2 PCF from the comparison sampler.
        vec4 lc = L_world * vec4(v_world + n * shadow_offset_m, 1.0);
        vec3 sc = lc.xyz * 0.5 + 0.5;
        lit = texture(shadow_map, vec3(sc.xy, sc.z - shadow_bias));
    }
    float light = ambient + diffuse * ndl * lit;
    out_rgb = vec4(min(albedo * light, vec3(1.0)), 1.0);
    out_depth = v_zcam;
}
"""

_SHADOW_VERTEX = """
#version 330
uniform mat4 L_world;
in vec3 in_pos;
void main() { gl_Position = L_world * vec4(in_pos, 1.0); }
"""

_SHADOW_FRAGMENT = """
#version 330
void main() { }
"""

SHADOW_MAP_PX = 4096
"""Side of the sun's depth map, texels (70 m of ground: 1.7 cm a texel)."""

_SKY_VERTEX = """
#version 330
in vec2 in_xy;
void main() { gl_Position = vec4(in_xy, 1.0, 1.0); }  // at the far plane: drawn only where nothing is
"""

_SKY_FRAGMENT = """
#version 330
uniform mat3 R_world_cam;
uniform vec4 fxfycxcy;
uniform vec3 horizon;
uniform vec3 zenith;
uniform vec3 below;
layout(location = 0) out vec4 out_rgb;
layout(location = 1) out float out_depth;
void main() {
    vec2 uv = gl_FragCoord.xy - vec2(0.5);
    vec3 d_cam = vec3((uv.x - fxfycxcy.z) / fxfycxcy.x, (uv.y - fxfycxcy.w) / fxfycxcy.y, 1.0);
    vec3 d = normalize(R_world_cam * d_cam);
    vec3 c;
    if (d.z >= 0.0) {
        c = horizon + (zenith - horizon) * pow(clamp(d.z, 0.0, 1.0), 0.6);
    } else {
        c = horizon + (below - horizon) * clamp(-d.z * 4.0, 0.0, 1.0);
    }
    out_rgb = vec4(c, 1.0);
    out_depth = 0.0;
}
"""


def create_egl_context():
    """A standalone moderngl context on EGL, or an error naming what to install."""
    try:
        import moderngl
    except ImportError as exc:
        raise DependencyMissingError(
            f"moderngl is not installed ({exc}); install the render extra: pip install 'swarmscan[render]'") from exc
    try:
        return moderngl.create_standalone_context(backend="egl", require=330)
    except Exception as exc:  # glcontext raises plain Exceptions with the loader's message
        msg = str(exc)
        hint = ""
        if "libEGL" in msg or "libGL" in msg or "cannot open" in msg.lower() or "egl" in msg.lower():
            hint = f"; install the Debian packages {DEBIAN_PACKAGES} (sudo apt-get install {DEBIAN_PACKAGES})"
        raise RenderError(f"cannot create an EGL OpenGL context: {msg}{hint}") from exc


def sun_light_matrix(world) -> tuple[np.ndarray, float, float]:
    """(4, 4) world -> sun clip-space orthographic matrix covering the scene; texel size (m); depth range (m)."""
    s = np.asarray(world.sun_dir_world, float)
    fwd = -s / np.linalg.norm(s)  # the light travels along -sun
    up = np.array([0.0, 0.0, 1.0]) if abs(fwd[2]) < 0.99 else np.array([0.0, 1.0, 0.0])
    right = np.cross(fwd, up)
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    V = np.concatenate([p.vertices for p in world.parts])
    a, b, c = V @ right, V @ up, V @ fwd
    pad = 0.5
    lo = np.array([a.min() - pad, b.min() - pad, c.min() - pad])
    hi = np.array([a.max() + pad, b.max() + pad, c.max() + pad])
    M = np.zeros((4, 4))
    for i, axis in enumerate((right, up, fwd)):
        scale = 2.0 / (hi[i] - lo[i])
        M[i, :3] = axis * scale
        M[i, 3] = -(lo[i] + hi[i]) / (hi[i] - lo[i])
    M[3, 3] = 1.0
    texel_m = float(max(hi[0] - lo[0], hi[1] - lo[1]) / SHADOW_MAP_PX)
    return M, texel_m, float(hi[2] - lo[2])


class GLRenderer:
    """Rasterises a :class:`~swarmscan.sim.world.World` with moderngl; see the module docstring."""

    name = "gl"

    def __init__(self, world, ctx=None, anisotropy: float = 1.0, mipmaps: bool = True) -> None:
        """``mipmaps=False`` (nearest texel, no anisotropy) exists only to show what aliasing does."""

        t0 = time.perf_counter()
        self.world = world
        self.ctx = ctx if ctx is not None else create_egl_context()
        self._own_ctx = ctx is None
        self.gl_renderer = self.ctx.info.get("GL_RENDERER", "?")
        with self.ctx:
            self._setup(world, anisotropy, mipmaps)
        log.info("GL renderer ready (%s): %d textures, %d draw batches in %.2f s", self.gl_renderer,
                 len(self._textures), len(self._batches), time.perf_counter() - t0)

    def _setup(self, world, anisotropy: float, mipmaps: bool) -> None:
        import moderngl

        self.prog = self.ctx.program(vertex_shader=_VERTEX, fragment_shader=_FRAGMENT)
        self.sky_prog = self.ctx.program(vertex_shader=_SKY_VERTEX, fragment_shader=_SKY_FRAGMENT)
        tri = np.array([-1.0, -1.0, 3.0, -1.0, -1.0, 3.0], np.float32)
        self._sky_vbo = self.ctx.buffer(tri.tobytes())
        self.sky_vao = self.ctx.vertex_array(self.sky_prog, [(self._sky_vbo, "2f", "in_xy")])
        self.prog["sun_dir"].value = tuple(float(v) for v in world.sun_dir_world)
        self.prog["ambient"].value = base.AMBIENT
        self.prog["diffuse"].value = base.DIFFUSE
        self.sky_prog["horizon"].value = base.SKY_HORIZON_RGB
        self.sky_prog["zenith"].value = base.SKY_ZENITH_RGB
        self.sky_prog["below"].value = base.SKY_BELOW_RGB
        max_aniso = float(getattr(self.ctx, "max_anisotropy", 1.0) or 1.0)
        self._textures = {}
        self._batches = []  # (texture, vao, buffer)
        groups: dict[str, list] = {}
        for p in world.parts:
            groups.setdefault(p.texture, []).append(p)
        for key, parts in groups.items():
            spec = world.texture_specs[key]
            img = world.texture_image(key, keep=False)
            tex = self.ctx.texture((img.shape[1], img.shape[0]), 3, np.ascontiguousarray(img).tobytes(), alignment=1)
            if mipmaps:
                tex.build_mipmaps()
                tex.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
                tex.anisotropy = min(anisotropy, max_aniso)
            else:
                tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
            tex.repeat_x = spec.tiled
            tex.repeat_y = spec.tiled
            self._textures[key] = tex
            data = []
            for p in parts:
                tri_idx = p.faces.reshape(-1)
                data.append(np.concatenate([p.vertices[tri_idx].astype(np.float32), p.normals[tri_idx],
                                            p.uv[tri_idx]], axis=1))
            arr = np.ascontiguousarray(np.concatenate(data).astype(np.float32))
            vbo = self.ctx.buffer(arr.tobytes())
            vao = self.ctx.vertex_array(self.prog, [(vbo, "3f 3f 2f", "in_pos", "in_normal", "in_uv")])
            self._batches.append((tex, vao, vbo))
        self._fbos: dict[tuple[int, int], object] = {}
        self._shadow_tex = None
        self.prog["use_shadows"].value = 0.0
        self.prog["shadow_map"].value = 1
        self.prog["tex"].value = 0
        if getattr(world.config, "shadows", False):
            self._make_shadow_map(world)

    def _make_shadow_map(self, world) -> None:
        """Render the static scene's depth as seen from the sun once; every frame then only looks it up."""
        import moderngl

        L, texel_m, depth_range_m = sun_light_matrix(world)
        size = SHADOW_MAP_PX
        self._shadow_tex = self.ctx.depth_texture((size, size))
        self._shadow_tex.compare_func = "<="
        self._shadow_tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
        self._shadow_tex.repeat_x = False
        self._shadow_tex.repeat_y = False
        fbo = self.ctx.framebuffer(depth_attachment=self._shadow_tex)
        sprog = self.ctx.program(vertex_shader=_SHADOW_VERTEX, fragment_shader=_SHADOW_FRAGMENT)
        Lb = np.ascontiguousarray(L.T, dtype=np.float32).tobytes()
        sprog["L_world"].write(Lb)
        fbo.use()
        self.ctx.viewport = (0, 0, size, size)
        fbo.clear(depth=1.0)
        self.ctx.enable(moderngl.DEPTH_TEST)
        self.ctx.disable(moderngl.CULL_FACE)
        for _tex, _vao, vbo in self._batches:
            svao = self.ctx.vertex_array(sprog, [(vbo, "3f 20x", "in_pos")])
            svao.render(moderngl.TRIANGLES)
            svao.release()
        fbo.release()
        sprog.release()
        self.prog["L_world"].write(Lb)
        self.prog["use_shadows"].value = 1.0
        self.prog["shadow_offset_m"].value = float(2.0 * texel_m)
        self.prog["shadow_bias"].value = float(1.0 * texel_m / depth_range_m)

    def _fbo(self, w: int, h: int):
        fbo = self._fbos.get((w, h))
        if fbo is None:
            color = self.ctx.renderbuffer((w, h), 4)
            depth_out = self.ctx.renderbuffer((w, h), 1, dtype="f4")
            zbuf = self.ctx.depth_renderbuffer((w, h))
            fbo = self.ctx.framebuffer(color_attachments=[color, depth_out], depth_attachment=zbuf)
            self._fbos[(w, h)] = fbo
        return fbo

    def render(self, T_world_cam: Pose, intrinsics: CameraIntrinsics) -> base.RenderResult:
        # Several contexts may live in one process (e.g. two worlds): make ours current first.
        with self.ctx:
            return self._render(T_world_cam, intrinsics)

    def _render(self, T_world_cam: Pose, intrinsics: CameraIntrinsics) -> base.RenderResult:
        import moderngl

        W, H = intrinsics.width, intrinsics.height
        fbo = self._fbo(W, H)
        fbo.use()
        self.ctx.viewport = (0, 0, W, H)
        T_cam_world = T_world_cam.inverse().matrix
        P = base.gl_projection(intrinsics)
        self.ctx.disable(moderngl.CULL_FACE)
        self.ctx.enable(moderngl.DEPTH_TEST)
        self.ctx.depth_func = "<"
        fbo.clear(depth=1.0)
        # GL matrices are column-major: write the transposes.
        self.prog["T_cam_world"].write(np.ascontiguousarray(T_cam_world.T, dtype=np.float32).tobytes())
        self.prog["P"].write(np.ascontiguousarray(P.T, dtype=np.float32).tobytes())
        if self._shadow_tex is not None:
            self._shadow_tex.use(1)
        for tex, vao, _ in self._batches:
            tex.use(0)
            vao.render(moderngl.TRIANGLES)
        # Sky last, at the far plane with "<=": only pixels no geometry covered run its shader.
        self.ctx.depth_func = "<="
        self.sky_prog["R_world_cam"].write(np.ascontiguousarray(T_world_cam.R.T, dtype=np.float32).tobytes())
        self.sky_prog["fxfycxcy"].value = (intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy)
        self.sky_vao.render(moderngl.TRIANGLES)
        self.ctx.depth_func = "<"
        rgba = np.frombuffer(fbo.read(components=4, attachment=0, alignment=1), np.uint8).reshape(H, W, 4)
        depth = np.frombuffer(fbo.read(components=1, attachment=1, dtype="f4", alignment=1), np.float32)
        depth = depth.reshape(H, W).copy()
        depth[depth <= 0.0] = np.inf
        return base.RenderResult(np.ascontiguousarray(rgba[:, :, :3]), depth)

    def close(self) -> None:
        if self.ctx is None:
            return
        with self.ctx:
            self._release()
        if self._own_ctx:
            self.ctx.release()
        self.ctx = None

    def _release(self) -> None:
        for fbo in self._fbos.values():
            fbo.release()
        self._fbos.clear()
        for _tex, vao, vbo in self._batches:
            vao.release()
            vbo.release()
        for tex in self._textures.values():
            tex.release()
        if self._shadow_tex is not None:
            self._shadow_tex.release()
            self._shadow_tex = None
        self._batches.clear()
        self._textures.clear()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
