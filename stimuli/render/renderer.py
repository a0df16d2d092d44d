"""Offscreen rendering of a Figure with pyrender: one scene per movie, in a RenderContext (the OpenGL context and
a renderer with its compiled shaders) that the movie opens, or that a build's worker keeps for its next movie.

The scene is built once (meshes uploaded once); each frame replaces the figure's vertices (render/skin.py:
the parts merged into one mesh, so one draw per pass instead of one per part), moves the camera and the
shadow square, and draws. pyrender 0.1.45's offscreen path is changed where it spends time without benefit here
(benchmarks/bench_render.py measures each row; README, "Measured figures"):

- its shader is a PBR shader with a 3x3 percentage-closer filter of 36 shadow-map reads per pixel; morphlab's
  matte shader (render/shaders) makes one filtered depth comparison (four texels, GL_TEXTURE_COMPARE_MODE);
- a textured floor is sampled through mipmaps, which on a CPU cost more than the rest of the shading; here the
  shader computes the checker or grid and box-filters it analytically (floor_defines);
- the directional shadow map covers the whole scene (our floor is tens of metres), 2048 float texels square;
  here it covers the smallest square around the figure that holds it in every frame (shadow_extent), in
  ``shadow_size`` 16-bit texels (512: texels of about 4 mm for a walk);
- it looks up each primitive's shader program and sorts the nodes on every draw; here once per movie;
- it always multisamples 4x and reads back depth too (and converts it to metres in numpy); here the
  anti-aliasing is a setting (antialiasing below) and only colour is read.

Anti-aliasing (settings ``samples``, ``antialias``): multisampling (MSAA: each pixel's coverage and depth tested
at ``samples`` points, shaded once, averaged when the frame is read) where the OpenGL renderer offers that sample
count for colour and depth renderbuffers; else, or when asked, supersampling: the frame drawn at k times the
width and height and box-filtered down in numpy (k x k samples, every one shaded). Mesa's llvmpipe (EGL and
OSMesa alike) offers 4 samples only: samples = 4 multisamples there, 2, 8 and 16 supersample on 2x2, 3x3 and
4x4 grids; NVIDIA's drivers commonly offer 2 to 16 or more, so there every count would multisample (the
manifest's renderer says which path was taken). What each costs is printed by benchmarks/bench_render.py.
The floor's pattern is box-filtered in the shader and shadows by their filtered lookup whatever the setting;
anti-aliasing is for the edges of the geometry (the figure's outline and parts, the horizon). Both paths average
the shader's gamma-encoded output, as a display's pixels would be averaged.

A movie's GL objects are released when its MovieRenderer closes, also after an error; a context, when its
owner closes it (a MovieRenderer closes the one it opened).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from morphlab.errors import ArgumentError, InputError
from morphlab.stimuli.render.camera import camera_poses, direction, look_at, placed, reference_direction
from morphlab.stimuli.render.figure import UP, Figure
from morphlab.stimuli.render.platform import load_pyrender, open_platform
from morphlab.stimuli.render.settings import RenderSettings
from morphlab.stimuli.render.skin import skins

SHADERS = Path(__file__).parent / "shaders"
FLOOR_MARGIN = 30.0  # m of floor beyond the figure's path on every side
FLOOR = "floor"  # node name
FLOOR_LINE = 1 / 16  # grid: line width, in tiles
SHADOW_CENTRE = 0.9  # m above the figure's ground point: the centre of the shadow square
SHADOW_MARGIN = 0.05  # m around the figure: the filtered lookup reads a texel beyond the edge


def linear(srgb) -> np.ndarray:
    """sRGB 0..1 -> linear, gamma 2 as the shader encodes its output (render/shaders/mesh.frag)."""
    return np.asarray(srgb, float) ** 2


def _renderer_class(platform: str):
    """pyrender.Renderer with the changes listed in the module docstring (pyrender imported for ``platform``): a
    class made for each RenderContext (a few class statements; a context serves many movies)."""
    load_pyrender(platform)  # pyrender imported for the platform: the imports below find it
    import pyrender
    from OpenGL import GL
    from pyrender.shader_program import ShaderProgram, ShaderProgramCache

    class Program(ShaderProgram):
        """Uniform locations looked up once, and a uniform left alone when it already holds the value: pyrender
        sets ~20 uniforms per node and frame, most the same for every node, each a slow PyOpenGL call."""

        def set_uniform(self, name, value, unsigned=False):
            known = self.__dict__.setdefault("_known", {})  # name -> (location, last value)
            loc, last = known.get(name, (None, None))
            if loc is None:
                loc = GL.glGetUniformLocation(self._program_id, name)
            if loc == -1 or (last is not None and np.array_equal(last, value)):
                known[name] = (loc, last)
                return
            known[name] = (loc, np.copy(value))
            super().set_uniform(name, value, unsigned)

    class Programs(ShaderProgramCache):
        """Programs with morphlab's defines (the floor's pattern) besides pyrender's."""

        def __init__(self, defines: dict):
            super().__init__(shader_dir=str(SHADERS))
            self.defines = defines

        def get_program(self, vertex_shader, fragment_shader, geometry_shader=None, defines=None):
            program = super().get_program(
                vertex_shader, fragment_shader, geometry_shader, {**(defines or {}), **self.defines}
            )
            program.__class__ = Program
            return program

    class Renderer(pyrender.Renderer):
        def __init__(self, width: int, height: int, samples: int, grid: int, shadow_size: int, defines: dict):
            # drawn at grid times the frame size (supersampling), read back at the frame size
            super().__init__(grid * width, grid * height)
            self._program_cache = Programs(defines)
            self.samples, self.grid, self.shadow_size = samples, grid, shadow_size
            self.shadow_view: np.ndarray | None = None  # (V, P) of the shadow square, set per frame
            self._buffers: list[int] = []
            self._programs: dict = {}  # (primitive id, flags, program flags) -> its program
            self._nodes = None  # the scene's mesh nodes in drawing order

        def clear_scene(self) -> None:
            """Release the last scene's meshes and textures (shadow map included), keep the shaders and buffers."""
            self._update_context(pyrender.Scene(), pyrender.RenderFlags.NONE)
            self._programs, self._nodes = {}, None  # keyed by primitive ids, which later objects may reuse

        def replace_vertices(self, primitive, data: np.ndarray) -> None:
            """Overwrite the vertex buffer of a primitive already in the context (same size and layout)."""
            GL.glBindBuffer(GL.GL_ARRAY_BUFFER, primitive._buffers[0])
            GL.glBufferSubData(GL.GL_ARRAY_BUFFER, 0, data.nbytes, data)

        def shadow_map(self, size: int):
            """A size x size depth texture, filtered, lit (1) outside; pyrender's is 2048 square, read texel by
            texel. After upload, compare_depth makes it compare."""
            sampler = pyrender.Sampler(magFilter=GL.GL_LINEAR, minFilter=GL.GL_LINEAR, wrapS=GL.GL_CLAMP_TO_BORDER,
                                       wrapT=GL.GL_CLAMP_TO_BORDER)  # fmt: skip
            return pyrender.Texture(width=size, height=size, source_channels="D", data_format=GL.GL_FLOAT,
                                    sampler=sampler)  # fmt: skip

        def compare_depth(self, texture) -> None:
            """Make a depth texture a 16-bit shadow sampler: one filtered lookup compares four texels (hardware
            PCF)."""
            GL.glBindTexture(GL.GL_TEXTURE_2D, texture._texid)
            # 16-bit depth: its steps, 1/65536 of the light's depth range (0.4 mm for a walk), are 30x
            # finer than the smallest shadow bias (mesh.frag), and half the bytes of pyrender's float map make the
            # lookups cheaper (0.7 ms per 640x480 frame on a CPU; the frames differ in a few shadow-edge pixels)
            GL.glTexImage2D(GL.GL_TEXTURE_2D, 0, GL.GL_DEPTH_COMPONENT16, texture.width, texture.height, 0,
                            GL.GL_DEPTH_COMPONENT, GL.GL_UNSIGNED_SHORT, None)  # fmt: skip
            GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_COMPARE_MODE, GL.GL_COMPARE_REF_TO_TEXTURE)
            GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_COMPARE_FUNC, GL.GL_LEQUAL)

        def _configure_main_framebuffer(self):
            if self._main_fb is not None:
                return
            w, h = self.viewport_width, self.viewport_height

            def storage(fmt, samples):
                rb = int(GL.glGenRenderbuffers(1))
                self._buffers.append(rb)
                GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, rb)
                if samples:
                    GL.glRenderbufferStorageMultisample(GL.GL_RENDERBUFFER, samples, fmt, w, h)
                else:
                    GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, fmt, w, h)
                return rb

            def framebuffer(color, depth=None):
                fb = int(GL.glGenFramebuffers(1))
                GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, fb)
                GL.glFramebufferRenderbuffer(GL.GL_DRAW_FRAMEBUFFER, GL.GL_COLOR_ATTACHMENT0, GL.GL_RENDERBUFFER, color)
                if depth is not None:
                    GL.glFramebufferRenderbuffer(
                        GL.GL_DRAW_FRAMEBUFFER, GL.GL_DEPTH_ATTACHMENT, GL.GL_RENDERBUFFER, depth
                    )
                return fb

            # _main_fb_ms is where pyrender draws; _main_fb is what is read (the same without multisampling)
            self._main_fb_ms = framebuffer(
                storage(GL.GL_RGBA8, self.samples), storage(GL.GL_DEPTH_COMPONENT24, self.samples)
            )
            self._main_fb = framebuffer(storage(GL.GL_RGBA8, 0)) if self.samples else self._main_fb_ms
            self._main_fb_dims = (w, h)

        def _delete_main_framebuffer(self):
            fbs = {fb for fb in (self._main_fb, self._main_fb_ms) if fb is not None}
            if fbs:
                GL.glDeleteFramebuffers(len(fbs), list(fbs))
            if self._buffers:
                GL.glDeleteRenderbuffers(len(self._buffers), self._buffers)
            self._buffers = []
            self._main_fb = self._main_fb_ms = None
            self._main_fb_dims = (None, None)

        def _read_main_framebuffer(self, scene, flags):
            w, h = self._main_fb_dims
            if self.samples:
                GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, self._main_fb_ms)
                GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, self._main_fb)
                GL.glBlitFramebuffer(0, 0, w, h, 0, 0, w, h, GL.GL_COLOR_BUFFER_BIT, GL.GL_NEAREST)
            GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, self._main_fb)
            GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
            data = GL.glReadPixels(0, 0, w, h, GL.GL_RGB, GL.GL_UNSIGNED_BYTE)
            image = np.frombuffer(data, np.uint8).reshape(h, w, 3)
            if self.grid > 1:
                image = box_downsample(image, self.grid)
            # GL's rows run bottom-up; reversing whole rows is a plain copy (dropping alpha in numpy was 4 ms)
            return image[::-1].copy(), None

        def _get_primitive_program(self, primitive, flags, program_flags):
            # once per primitive and pass: pyrender rebuilds the defines and the cache key on every draw
            key = (id(primitive), flags, program_flags)
            if key not in self._programs:
                self._programs[key] = super()._get_primitive_program(primitive, flags, program_flags)
            return self._programs[key]

        def _sorted_mesh_nodes(self, scene):
            # all opaque, so the order is only the depth test's: pyrender sorts by camera distance on every pass
            if self._nodes is None:
                self._nodes = super()._sorted_mesh_nodes(scene)
            return self._nodes

        def _configure_shadow_mapping_viewport(self, light, flags):
            super()._configure_shadow_mapping_viewport(light, flags)
            GL.glViewport(0, 0, self.shadow_size, self.shadow_size)

        def _get_light_cam_matrices(self, scene, light_node, flags):
            return self.shadow_view

        def _shadow_mapping_pass(self, scene, light_node, flags):
            # the floor casts no shadow, and drawing it would fill the whole shadow map
            hidden = [n.mesh for n in scene.mesh_nodes if n.name == FLOOR and n.mesh.is_visible]
            for mesh in hidden:
                mesh.is_visible = False
            try:
                super()._shadow_mapping_pass(scene, light_node, flags)
            finally:
                for mesh in hidden:
                    mesh.is_visible = True

    return Renderer


def box_downsample(image: np.ndarray, k: int) -> np.ndarray:
    """(k h, k w, c) uint8 -> (h, w, c) uint8: the mean of each k x k block, rounded half up (the supersampled
    frame's filter; slices added in uint16, which is faster than a reshaped sum)."""
    big_h, big_w, c = image.shape
    h, w = big_h // k, big_w // k
    rows = image.reshape(h, k, big_w, c)
    acc = rows[:, 0].astype(np.uint16)
    for i in range(1, k):
        acc += rows[:, i]
    cols = acc.reshape(h, w, k, c)
    out = cols[:, :, 0].copy()
    for j in range(1, k):
        out += cols[:, :, j]
    out += k * k // 2
    out //= k * k
    return out.astype(np.uint8)


def antialiasing(settings: RenderSettings, offered: tuple[int, ...]) -> tuple[int, int]:
    """(MSAA samples, supersampling grid k) for the settings on a renderer that multisamples ``offered`` counts:
    (0, 1) is neither. See the module docstring.

    Raises
    ------
    InputError
        antialias = "msaa" with a sample count the renderer does not offer.
    """
    n, method = settings.samples, settings.antialias
    if n == 0:
        return 0, 1
    if method == "supersample":
        return 0, math.isqrt(n)
    if n in offered:
        return n, 1
    if method == "msaa":
        counts = ", ".join(map(str, offered)) or "none"
        raise InputError("render.samples", None, f"this OpenGL renderer multisamples with {counts} samples, not "
                         f"{n}; choose one of those, or antialias = \"auto\" or \"supersample\"")  # fmt: skip
    return 0, math.ceil(math.sqrt(n))


def describe_antialiasing(samples: int, grid: int) -> str:
    """How a frame was anti-aliased, in words (the last part of RenderContext.renderer_name)."""
    if samples:
        return f"MSAA {samples}x"
    return f"supersampling {grid}x{grid}" if grid > 1 else "no anti-aliasing"


def offered_samples() -> tuple[int, ...]:
    """The MSAA sample counts the current context offers for both an RGBA8 and a 24-bit depth renderbuffer."""
    from OpenGL import GL

    counts = []
    for fmt in (GL.GL_RGBA8, GL.GL_DEPTH_COMPONENT24):
        n = int(GL.glGetInternalformativ(GL.GL_RENDERBUFFER, fmt, GL.GL_NUM_SAMPLE_COUNTS, 1))
        found = np.zeros(max(n, 1), np.int32)
        if n:
            GL.glGetInternalformativ(GL.GL_RENDERBUFFER, fmt, GL.GL_SAMPLES, n, found)
        counts.append({int(v) for v in found[:n]})
    return tuple(sorted(counts[0] & counts[1]))


def context_key(settings: RenderSettings) -> tuple:
    """What a RenderContext is made for: platform, frame size, anti-aliasing, shadow map size, the floor's shader
    code."""
    s = settings
    return (s.platform, s.width, s.height, s.samples, s.antialias, s.light.shadow_size,
            *sorted(floor_defines(s).items()))  # fmt: skip


class RenderContext:
    """An OpenGL context and a renderer with its compiled shaders, for the settings of context_key: the movies of a
    build reuse one (opening EGL and compiling the shaders is a fixed cost per context). Its owner closes it.
    renderer_name: the OpenGL renderer, its version and the anti-aliasing taken (e.g. "llvmpipe (LLVM 15.0.6, 256
    bits); 4.5 (Core Profile) Mesa 22.3.6; MSAA 4x"), which a manifest records, since frames drawn by different
    renderers may differ; ``samples`` and ``grid``: the anti-aliasing (antialiasing)."""

    def __init__(self, settings: RenderSettings):
        self.key = context_key(settings)
        self.platform = open_platform(settings.platform, settings.width, settings.height)
        self.renderer = None
        try:
            self.pyrender = load_pyrender(settings.platform)
            from OpenGL import GL

            self.samples, self.grid = antialiasing(settings, offered_samples())
            big = self.grid * max(settings.width, settings.height)
            limit = int(GL.glGetIntegerv(GL.GL_MAX_RENDERBUFFER_SIZE))
            if big > limit:
                raise InputError("render.samples", None, f"supersampling {self.grid}x{self.grid} draws {big} pixels "
                                 f"across, more than this OpenGL renderer's {limit}; choose fewer samples or a "
                                 f"smaller frame")  # fmt: skip
            self.renderer = _renderer_class(settings.platform)(settings.width, settings.height, self.samples,
                                                               self.grid, settings.light.shadow_size,
                                                               floor_defines(settings))  # fmt: skip
            gl = [GL.glGetString(n).decode() for n in (GL.GL_RENDERER, GL.GL_VERSION)]
            self.renderer_name = "; ".join([*gl, describe_antialiasing(self.samples, self.grid)])
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Release the renderer's GL objects and the context (safe to call twice)."""
        renderer, self.renderer = self.renderer, None
        platform, self.platform = self.platform, None
        try:
            if renderer is not None and platform is not None:
                platform.make_current()
                renderer.delete()
        finally:
            if platform is not None:
                platform.delete_context()


class MovieRenderer:
    """Renders the frames of one Figure with one settings; use as a context manager (releases GL resources).

    context: a RenderContext for these settings to draw with, kept open at the end (this movie's meshes and
    shadow map are released); by default the MovieRenderer opens its own and closes it.
    ``camera``: the settings' camera as placed (render/camera.py placed): with ``fill``, at the distance and
    target height that the framing chose.

    Examples
    --------
    >>> from morphlab.stimuli import builtin_prototypes
    >>> from morphlab.stimuli.render.figure import avatar
    >>> fig = avatar(builtin_prototypes()["walk"])
    >>> with MovieRenderer(fig, RenderSettings(width=64, height=48)) as r:
    ...     r.frame(0).shape
    (48, 64, 3)
    """

    def __init__(self, figure: Figure, settings: RenderSettings, context: RenderContext | None = None):
        self.figure, self.settings = figure, settings
        if context is not None and context.key != context_key(settings):
            raise ArgumentError("MovieRenderer", "context", "expected a RenderContext made for these settings "
                                "(platform, size, anti-aliasing, shadow map, floor), found one made for "
                                "others")  # fmt: skip
        self._own = context is None
        ctx = RenderContext(settings) if context is None else context
        if ctx.renderer is None:
            raise ArgumentError("MovieRenderer", "context", "expected an open RenderContext, found a closed one")
        self._context: RenderContext | None = ctx
        self._platform, self._pyrender, self._renderer = ctx.platform, ctx.pyrender, ctx.renderer
        self.renderer_name = ctx.renderer_name
        try:
            self._build()
        except BaseException:
            self.close()
            raise

    def _build(self) -> None:
        pr, st, fig = self._pyrender, self.settings, self.figure
        self.scene = pr.Scene(bg_color=[*st.background, 1.0], ambient_light=np.full(3, st.light.ambient))
        # the figure as one mesh per shading kind (render/skin.py): matte parts coloured per vertex, glowing dots
        kinds = {name: "glow" if name == "dots" else "matte" for name in fig.colors}
        self._skins = []
        for kind, skin in skins(fig, {n: linear(getattr(st.colors, n)) for n in kinds}, kinds).items():
            if kind == "glow":  # self-lit dots: no shading
                material = pr.MetallicRoughnessMaterial(
                    baseColorFactor=[0, 0, 0, 1], emissiveFactor=linear(st.colors.dots)
                )
            else:
                material = pr.MetallicRoughnessMaterial(baseColorFactor=np.ones(4), metallicFactor=0.0,
                                                        roughnessFactor=1.0)  # fmt: skip
            v = skin.vertices(fig.poses[0], fig.visible[0])
            prim = pr.Primitive(positions=v[:, :3], normals=v[:, 3:6], color_0=v[:, 6:], indices=skin.faces,
                                material=material)  # fmt: skip
            self.scene.add(pr.Mesh([prim]))
            self._skins.append((prim, skin))
        if st.floor.pattern != "none":
            self.scene.add(self._floor(), name=FLOOR)
        self.camera = placed(fig, st.camera, st.width / st.height)  # fill: the framing's distance, height
        self._cameras = camera_poses(fig, self.camera)
        yfov = np.radians(st.camera.fov)
        self._camera = self.scene.add(
            pr.PerspectiveCamera(yfov=yfov, aspectRatio=st.width / st.height, znear=0.05, zfar=200.0),
            pose=self._cameras[0],
        )
        self._flags = pr.RenderFlags.OFFSCREEN
        ref = reference_direction(fig, st.camera.reference)
        towards = direction(ref, st.camera.azimuth + st.light.azimuth, st.light.elevation)  # to the light
        light = pr.DirectionalLight(color=np.ones(3), intensity=st.light.intensity)
        if st.light.shadows:
            light.shadow_texture = self._renderer.shadow_map(st.light.shadow_size)
            self._flags |= pr.RenderFlags.SHADOWS_DIRECTIONAL
        self._towards = towards
        self.scene.add(light, pose=look_at(towards, np.zeros(3)))
        given = st.light.shadow_extent  # a half-width in m, or "auto"
        ext = self._shadow_extent = shadow_extent(fig, towards) if isinstance(given, str) else given
        self._shadow_p = pr.OrthographicCamera(
            xmag=ext, ymag=ext, znear=0.1, zfar=4 * ext + 20.0
        ).get_projection_matrix()
        self._platform.make_current()
        self._renderer._update_context(self.scene, self._flags)  # upload once; frames only replace vertices
        if st.light.shadows:
            self._renderer.compare_depth(light.shadow_texture)

    def _floor(self):
        pr, fl, fig = self._pyrender, self.settings.floor, self.figure
        lo = fig.focus.min(axis=0) - FLOOR_MARGIN
        hi = fig.focus.max(axis=0) + FLOOR_MARGIN
        y = fig.floor if fl.height == "auto" else fl.height
        corners = np.array([[lo[0], y, lo[2]], [hi[0], y, lo[2]], [hi[0], y, hi[2]], [lo[0], y, hi[2]]])
        prim = self._pyrender.Primitive(
            positions=corners,
            normals=np.tile(UP, (4, 1)),
            texcoord_0=corners[:, [0, 2]] / fl.tile,  # the pattern is the shader's (floor_defines)
            indices=np.array([[0, 2, 1], [0, 3, 2]]),
            material=pr.MetallicRoughnessMaterial(metallicFactor=0.0, roughnessFactor=1.0),
        )
        return pr.Mesh([prim])

    def frame(self, k: int) -> np.ndarray:
        """Frame k as an (height, width, 3) uint8 RGB image."""
        fig = self.figure
        self._platform.make_current()
        for prim, skin in self._skins:
            v = skin.vertices(fig.poses[k], fig.visible[k])  # the layout of prim's vertex buffer
            self._renderer.replace_vertices(prim, v)
        self.scene.set_pose(self._camera, self._cameras[k])
        if self.settings.light.shadows:
            centre = fig.focus[k] + SHADOW_CENTRE * UP
            eye = centre + (2 * self._shadow_extent + 10.0) * self._towards
            self._renderer.shadow_view = (np.linalg.inv(look_at(eye, centre)), self._shadow_p)
        color, _ = self._renderer.render(self.scene, self._flags)
        return color

    def close(self) -> None:
        """Release this movie's GL objects, and the context unless it was given (safe to call twice)."""
        context, self._context = self._context, None
        if context is None:
            return
        if self._own:
            context.close()
        elif context.renderer is not None:
            context.platform.make_current()
            context.renderer.clear_scene()

    def __enter__(self) -> MovieRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def shadow_extent(fig: Figure, towards: np.ndarray) -> float:
    """Half-width (m) of the smallest shadow square, centred as in MovieRenderer.frame, that holds every visible
    part of the figure in every frame, seen from the light (towards it: ``towards``): each part's bounding sphere,
    projected on the light's view plane, plus SHADOW_MARGIN. One value per movie, so that the shadow's texel size
    does not change from frame to frame. A walk needs about 1 m, a third of a fixed 3 m square: 512 texels over it
    are finer (3.7 mm) than 1024 over 3 m (5.9 mm), and fewer to draw."""
    spheres = []
    for mesh in fig.meshes:
        v = np.asarray(mesh.vertices, float)
        mid = 0.5 * (v.min(axis=0) + v.max(axis=0))
        spheres.append((*mid, np.linalg.norm(v - mid, axis=1).max()))
    mid, radius = np.array(spheres)[:, :3], np.array(spheres)[:, 3]
    world = np.einsum("fnij,nj->fni", fig.poses[..., :3, :3], mid) + fig.poses[..., :3, 3]  # (F, N, 3)
    d = world - (fig.focus + SHADOW_CENTRE * UP)[:, None]
    t = towards / np.linalg.norm(towards)
    across = np.linalg.norm(d - (d @ t)[..., None] * t, axis=-1) + radius
    reach = across[fig.visible].max(initial=0.0)
    return float(reach + SHADOW_MARGIN)


def floor_defines(settings: RenderSettings) -> dict:
    """The floor's pattern for the shader (render/shaders/mesh.frag): pattern, linear colours, line width."""
    fl = settings.floor
    light, dark = (f"vec3({', '.join(f'{v:.6f}' for v in linear(c))})" for c in fl.colors)
    return {"FLOOR_CHECKER": int(fl.pattern == "checker"), "FLOOR_LIGHT": light, "FLOOR_DARK": dark,
            "FLOOR_LINE": f"{FLOOR_LINE:.6f}"}  # fmt: skip
