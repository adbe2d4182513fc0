"""Start MiniWorld headless (EGL, no display) and say in one line what is missing when it can't.

MiniWorld draws through pyglet 1.5's fixed-function OpenGL. Without a display, pyglet must be
told ``options["headless"] = True`` *before* anything imports ``pyglet.gl`` (setting
``PYOPENGL_PLATFORM=egl`` is read too late). Each missing piece of the stack fails with its
own exception, at import or at the first window; `engine_error` maps each to an
`Engine3DError` that names the pip extra or the Debian package to install.
"""

from __future__ import annotations

import importlib
import re
from types import ModuleType

from vlmsearch.errors import Engine3DError

__all__ = ["DEBIAN_PACKAGES", "engine_error", "load_miniworld"]

#: The Debian packages of the headless stack (EGL + Mesa's software rasteriser + GLU +
#: the font library pyglet's text label needs): what .ci/run installs where a library lacks.
DEBIAN_PACKAGES = (
    "libegl1",
    "libegl-mesa0",
    "libgl1",
    "libgl1-mesa-dri",
    "libglu1-mesa",
    "libfreetype6",
)

_EXTRA = "pip install 'vlmsearch[3d]'"

#: pyglet's loader names the library it could not open: ``Library "GLU" not found.``
_LIBRARY = re.compile(r'Library "([A-Za-z0-9_]+)" not found')

#: library pyglet could not load -> the Debian package that ships it
_PACKAGE_OF = {
    "EGL": "libegl1",
    "GL": "libgl1",
    "GLU": "libglu1-mesa",
    "freetype": "libfreetype6",
}

#: the modules the world needs, imported in this order (tests replace `_import`)
_MODULES = ("pyglet", "miniworld", "miniworld.miniworld", "miniworld.entity", "miniworld.opengl")

_import = importlib.import_module


def engine_error(exc: BaseException) -> Engine3DError | None:
    """The one-line `Engine3DError` for a failure to start the engine, or None when `exc` is
    not one of the known ones (the caller re-raises it unchanged)."""
    name = type(exc).__name__
    text = str(exc)
    if isinstance(exc, ModuleNotFoundError) and (exc.name or "").split(".")[0] in (
        "miniworld",
        "pyglet",
    ):
        return Engine3DError(f"the 3D world needs the 3d extra ({exc.name} is missing): {_EXTRA}")
    if isinstance(exc, ImportError) and (m := _LIBRARY.search(text)):
        lib = m.group(1)
        pkg = _PACKAGE_OF.get(lib)
        if pkg is None:
            return Engine3DError(f"the 3D world cannot load the system library {lib!r}")
        return Engine3DError(
            f"the 3D world needs the {lib} library: apt-get install {pkg} (Debian/Ubuntu)"
        )
    if isinstance(exc, ImportError) and "glBegin" in text:
        # pyglet 2 dropped the fixed-function GL calls MiniWorld draws with
        return Engine3DError(f"MiniWorld needs pyglet<2 (pyglet 2 is installed): {_EXTRA}")
    if name == "NoSuchConfigException":
        return Engine3DError(
            "the 3D world found no EGL device (no OpenGL driver): "
            "apt-get install libegl-mesa0 libgl1-mesa-dri (Debian/Ubuntu)"
        )
    if name == "NoSuchDisplayException":
        return Engine3DError(
            "pyglet was imported for a display before vlmsearch could make it headless: "
            "load the 3D world (world3d.headless.load_miniworld) before importing pyglet.gl"
        )
    return None


def load_miniworld() -> ModuleType:
    """Import MiniWorld headless and return the ``miniworld`` package.

    Raises `Engine3DError` (one line) when the ``3d`` extra or a system library is missing.
    """
    try:
        pyglet = _import("pyglet")
        # before anything imports pyglet.gl: render through EGL, with no display
        pyglet.options["headless"] = True
        for module in _MODULES[1:]:
            _import(module)
    except Exception as exc:  # the engine's failures come as several exception types
        err = engine_error(exc)
        if err is None:
            raise
        raise err from exc
    return _import("miniworld")
