"""The engine starts headless, and every way it fails to start is one line naming the fix.

The failures are the ones the feasibility spike recorded for each missing piece (pip extra,
pyglet 2, each Debian library); they are raised here through the loader's import hook
instead of by uninstalling anything."""

from __future__ import annotations

from types import ModuleType, SimpleNamespace
from typing import Any

import numpy as np
import pytest

from vlmsearch.errors import ConfigError, Engine3DError
from vlmsearch.world.floorplan import FloorPlan
from vlmsearch.world3d import headless, scene
from vlmsearch.world3d.scene import Candidate3D, build_scene


class NoSuchConfigException(Exception):  # the name pyglet.window raises without a driver
    pass


class NoSuchDisplayException(Exception):  # pyglet.canvas.xlib's, when headless came too late
    pass


def _missing(name: str) -> ModuleNotFoundError:
    return ModuleNotFoundError(f"No module named {name!r}", name=name)


CASES = [
    (_missing("miniworld"), ["pip install 'vlmsearch[3d]'", "miniworld"]),
    (_missing("pyglet"), ["pip install 'vlmsearch[3d]'", "pyglet"]),
    (ImportError('Library "EGL" not found.'), ["apt-get install libegl1"]),
    (ImportError('Library "GL" not found.'), ["apt-get install libgl1"]),
    (ImportError('Library "GLU" not found.'), ["apt-get install libglu1-mesa"]),
    (ImportError('Library "freetype" not found.'), ["apt-get install libfreetype6"]),
    (NoSuchConfigException("No standard config is available."), ["libegl-mesa0 libgl1-mesa-dri"]),
    (ImportError("cannot import name 'glBegin' from 'pyglet.gl'"), ["pyglet<2", "[3d]"]),
    (NoSuchDisplayException('Cannot connect to "None"'), ["headless"]),
]


@pytest.mark.parametrize(("exc", "words"), CASES, ids=[repr(c[0])[:40] for c in CASES])
@pytest.mark.parametrize("failing", ["pyglet", "miniworld.miniworld"])
def test_each_failure_is_one_line_naming_the_fix(
    monkeypatch: pytest.MonkeyPatch, exc: Exception, words: list[str], failing: str
) -> None:
    options: dict[str, Any] = {}

    def fake_import(name: str) -> Any:
        if name == failing:
            raise exc
        return SimpleNamespace(options=options)

    monkeypatch.setattr(headless, "_import", fake_import)
    with pytest.raises(Engine3DError) as info:
        headless.load_miniworld()
    msg = str(info.value)
    assert "\n" not in msg and all(w in msg for w in words), msg
    assert info.value.__cause__ is exc
    assert isinstance(info.value, ConfigError)  # the CLI's one-line, exit-2 errors
    if failing != "pyglet":  # headless was set before miniworld was imported
        assert options == {"headless": True}


def test_an_unknown_failure_is_not_masked(monkeypatch: pytest.MonkeyPatch) -> None:
    def fake_import(name: str) -> Any:
        raise ZeroDivisionError("a bug, not a missing library")

    monkeypatch.setattr(headless, "_import", fake_import)
    with pytest.raises(ZeroDivisionError):
        headless.load_miniworld()
    assert headless.engine_error(ImportError('Library "X11" not found.')) is not None
    assert headless.engine_error(ImportError("No module named 'numpy'")) is None


def test_a_missing_font_library_at_construction_is_translated(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # MiniWorld builds a pyglet text label in its constructor: libfreetype6 fails there
    def world(**_: Any) -> Any:
        raise ImportError('Library "freetype" not found.')

    fake = SimpleNamespace(
        WallSpec=lambda *a: a,
        EntitySpec=lambda *a, **k: a,
        COLORS={"red": np.array([1.0, 0.0, 0.0])},
        SceneEnv=world,
    )
    monkeypatch.setattr(scene, "_engine_module", lambda: fake)
    with pytest.raises(Engine3DError, match="apt-get install libfreetype6"):
        build_scene(FloorPlan.open(3, 3), [Candidate3D((1, 1), "box", "red")],
                    rng=np.random.default_rng(0))  # fmt: skip


def test_the_real_engine_loads_headless(engine: ModuleType) -> None:
    import pyglet

    assert pyglet.options["headless"] is True
    assert pyglet.version.startswith("1.5")  # MiniWorld's fixed-function GL needs pyglet < 2
    assert engine.__name__ == "miniworld"
    from miniworld.entity import COLOR_NAMES

    assert tuple(COLOR_NAMES) == scene.COLOURS
