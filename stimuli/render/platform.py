"""The OpenGL platform of the offscreen renderer, chosen before pyrender (and PyOpenGL) are imported.

- ``egl`` (default): EGL without a display. On a CPU machine that is Mesa's software device (llvmpipe), on a
  GPU machine the vendor's EGL device (NVIDIA).
- ``osmesa``: Mesa's off-screen software renderer (``libOSMesa.so``, Debian/Ubuntu package ``libosmesa6``).
  pyrender 0.1.45 imports ``OSMesaCreateContextAttribs`` from PyOpenGL, which PyOpenGL 3.1.0 (the version
  pyrender pins) lacks, and PyOpenGL 3.1.0 also gives the current OSMesa context an unhashable type. So
  morphlab binds the three OSMesa calls it needs itself (ctypes, below) and fixes that return type: OSMesa
  works with the pinned PyOpenGL, no second installation needed. PyOpenGL >= 3.1.10 works as well.

PyOpenGL reads ``PYOPENGL_PLATFORM`` once, when ``OpenGL`` is first imported, so a process renders with one
platform; asking for another one later is an error that says so.

pyrender 0.1.45 predates numpy 2 and uses ``np.infty`` (removed in numpy 2) for mesh bounds, which every
shadow pass computes; ``load_pyrender`` restores that alias before importing it.
"""

from __future__ import annotations

import ctypes
import os
import sys

from morphlab.errors import InputError

PLATFORMS = ("egl", "osmesa")
_INSTALL = {
    "egl": "Mesa's EGL (Debian/Ubuntu: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri) or a GPU driver "
    "with EGL (NVIDIA)",
    "osmesa": "Mesa's OSMesa (Debian/Ubuntu: apt-get install libosmesa6)",
}


class RenderPlatformError(InputError):
    """The OpenGL platform cannot start: says which platform and what to install."""

    def __init__(self, platform: str, reason: str):
        super().__init__(
            "render.platform",
            None,
            f"the {platform!r} OpenGL platform cannot start ({reason}); install {_INSTALL[platform]}, "
            f"or choose the other platform ({' or '.join(p for p in PLATFORMS if p != platform)})",
        )


def load_pyrender(platform: str = "egl"):
    """Import pyrender for ``platform`` ("egl" or "osmesa") and return the module.

    Raises InputError when the platform is unknown or another one is already loaded in this process.
    """
    if platform not in PLATFORMS:
        raise InputError("render.platform", None, f"expected one of {', '.join(PLATFORMS)}, found {platform!r}")
    current = os.environ.get("PYOPENGL_PLATFORM")
    if "OpenGL" in sys.modules and current != platform:
        raise InputError(
            "render.platform",
            None,
            f"this process already uses the {current or 'default'!r} OpenGL platform; PyOpenGL cannot switch to "
            f"{platform!r} (render with it in a new process)",
        )
    os.environ["PYOPENGL_PLATFORM"] = platform
    import numpy as np

    if not hasattr(np, "infty"):
        # pyrender 0.1.45 (mesh.py) still spells it so; numpy 2 (and its stubs) dropped the name
        np.infty = np.inf  # type: ignore[attr-defined]
    try:
        import pyrender
    except ImportError as exc:
        raise RenderPlatformError(platform, str(exc)) from None
    return pyrender


def open_platform(platform: str, width: int, height: int):
    """A started pyrender Platform (its context current) of the given kind; RenderPlatformError otherwise."""
    load_pyrender(platform)
    try:
        if platform == "egl":
            from pyrender.platforms import egl

            ctx = egl.EGLPlatform(
                width, height, device=egl.get_device_by_index(int(os.environ.get("EGL_DEVICE_ID", 0)))
            )
        else:
            ctx = _osmesa_platform()(width, height)
        ctx.init_context()
        ctx.make_current()
    except RenderPlatformError:
        raise
    except Exception as exc:  # EGL/OSMesa report failures as assertions, ctypes or GL errors
        raise RenderPlatformError(platform, f"{type(exc).__name__}: {exc}".strip(": ")) from None
    return ctx


def _osmesa_platform():
    """pyrender Platform class for OSMesa that needs only PyOpenGL 3.1.0 (see module docstring)."""
    from OpenGL.platform import PLATFORM
    from pyrender.platforms.base import Platform

    # OSMesa constants (GL/osmesa.h)
    attrs = (0x22, 0x1908, 0x30, 24, 0x33, 0x34, 0x36, 3, 0x37, 3, 0)  # FORMAT RGBA, DEPTH 24, core 3.3
    try:
        lib = PLATFORM.OSMesa
        create, make_current, destroy = lib.OSMesaCreateContextAttribs, lib.OSMesaMakeCurrent, lib.OSMesaDestroyContext
    except (AttributeError, ImportError, OSError) as exc:
        raise RenderPlatformError("osmesa", f"libOSMesa not usable: {exc}") from None
    create.restype, create.argtypes = ctypes.c_void_p, [ctypes.POINTER(ctypes.c_int), ctypes.c_void_p]
    make_current.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int, ctypes.c_int, ctypes.c_int]
    destroy.argtypes = [ctypes.c_void_p]
    PLATFORM.GetCurrentContext.restype = ctypes.c_void_p  # PyOpenGL 3.1.0 returns an unhashable pointer type

    class OSMesaPlatform(Platform):
        def init_context(self):
            self._context = create((ctypes.c_int * len(attrs))(*attrs), None)
            if not self._context:
                raise RenderPlatformError("osmesa", "OSMesaCreateContextAttribs failed (no OpenGL 3.3 core)")
            # the window-system buffer is never read: frames are drawn into and read from a framebuffer object
            self._buffer = (ctypes.c_ubyte * (4 * self.viewport_width * self.viewport_height))()

        def make_current(self):
            if not make_current(self._context, self._buffer, 0x1401, self.viewport_width, self.viewport_height):
                raise RenderPlatformError("osmesa", "OSMesaMakeCurrent failed")

        def make_uncurrent(self):
            pass

        def delete_context(self):
            if getattr(self, "_context", None):  # base __del__ calls this again
                destroy(self._context)
                self._context = None

        def supports_framebuffers(self):
            return True

    return OSMesaPlatform
