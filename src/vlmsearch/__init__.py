"""vlmsearch: robot target search with vision-language models under spatial-semantic uncertainty.

The world (`vlmsearch.world`) owns the truth; the agent (`vlmsearch.belief`,
`vlmsearch.planning`) only sees observations; `vlmsearch.vlm` turns images into
attribute distributions; `vlmsearch.study` runs the paper's two experiments.

This module is the public front door (docs/api.md lists the same names, and
`tests/test_public_api.py` guards both): the presets, `run_episode`, the environments,
the study runner and the registries' ``register_*``. The names are loaded on first use
(PEP 562 module ``__getattr__``), so ``import vlmsearch`` — and with it the command line's
``--help`` — imports no numpy, pandas or study code.

Gymnasium: importing vlmsearch registers ``vlmsearch/TargetSearch-v0`` and
``vlmsearch/TeamSearch-v0`` where gymnasium is installed (Minigrid's convention). Because
importing gymnasium costs about 0.3 s, it is not imported here: if it is already imported
the environments are registered at once, otherwise they are registered the moment
gymnasium is imported (a finder on `sys.meta_path` that runs `register_envs` after
gymnasium's own module body), so ``import vlmsearch; import gymnasium; gymnasium.make(...)``
works in either order.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
from importlib.metadata import PackageNotFoundError, version
from types import ModuleType
from typing import TYPE_CHECKING, Any

try:
    __version__ = version("vlmsearch")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"

#: Public name -> "module:attribute" (an attribute path may have dots: a registry's method).
_EXPORTS: dict[str, str] = {
    # configuration
    "Preset": "vlmsearch.config:Preset",
    "PRESETS": "vlmsearch.config:PRESETS",
    "get_preset": "vlmsearch.config:get_preset",
    "apply_overrides": "vlmsearch.config:apply_overrides",
    # one episode, its result and its trace
    "run_episode": "vlmsearch.episode:run_episode",
    "EpisodeResult": "vlmsearch.episode:EpisodeResult",
    "write_trace": "vlmsearch.episode:write_trace",
    # the environments
    "SearchEnv": "vlmsearch.env:SearchEnv",
    "TeamSearchEnv": "vlmsearch.env.team:TeamSearchEnv",
    # studies
    "StudySpec": "vlmsearch.study.engine:StudySpec",
    "run_study": "vlmsearch.study.engine:run_study",
    "run_search_study": "vlmsearch.study.search_study:run_search_study",
    "Condition": "vlmsearch.study.conditions:Condition",
    "parse_conditions": "vlmsearch.study.conditions:parse_conditions",
    # the registries and their register_* (plugins: entry points, docs/extending.md)
    "register_planner": "vlmsearch.planning:register_planner",
    "register_backend": "vlmsearch.vlm:BACKENDS.register",
    "register_interface": "vlmsearch.vlm:INTERFACES.register",
    "register_stopping_rule": "vlmsearch.planning.stopping:STOPPING_RULES.register",
    "register_query_policy": "vlmsearch.planning.query_policy:QUERY_POLICIES.register",
    "register_executor": "vlmsearch.study.executors:EXECUTORS.register",
    "register_colors": "vlmsearch.world.colors:register_colors",
}

#: Written out (not computed) so linters and type checkers read it; a test checks it
#: equals `_EXPORTS`.
__all__ = [
    "PRESETS",
    "Condition",
    "EpisodeResult",
    "Preset",
    "SearchEnv",
    "StudySpec",
    "TeamSearchEnv",
    "__version__",
    "apply_overrides",
    "get_preset",
    "parse_conditions",
    "register_backend",
    "register_colors",
    "register_executor",
    "register_interface",
    "register_planner",
    "register_query_policy",
    "register_stopping_rule",
    "run_episode",
    "run_search_study",
    "run_study",
    "write_trace",
]

if TYPE_CHECKING:  # the same names for type checkers and IDEs (never run)
    from vlmsearch.config import PRESETS, Preset, apply_overrides, get_preset
    from vlmsearch.env import SearchEnv
    from vlmsearch.env.team import TeamSearchEnv
    from vlmsearch.episode import EpisodeResult, run_episode, write_trace
    from vlmsearch.planning import register_planner
    from vlmsearch.study.conditions import Condition, parse_conditions
    from vlmsearch.study.engine import StudySpec, run_study
    from vlmsearch.study.search_study import run_search_study
    from vlmsearch.world.colors import register_colors

    register_backend: Any
    register_interface: Any
    register_stopping_rule: Any
    register_query_policy: Any
    register_executor: Any


def __getattr__(name: str) -> Any:
    """Load a public name on first use (PEP 562) and keep it in the module's namespace."""
    target = _EXPORTS.get(name)
    if target is None:
        raise AttributeError(f"module 'vlmsearch' has no attribute {name!r}")
    module, _, path = target.partition(":")
    obj: Any = importlib.import_module(module)
    for part in path.split("."):
        obj = getattr(obj, part)
    globals()[name] = obj
    return obj


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})


# -- Gymnasium registration --------------------------------------------------------------------

_GYM = "gymnasium"


class _RegisterAfterExec(importlib.abc.Loader):
    """Gymnasium's own loader, then `register_envs` once its module body has run."""

    def __init__(self, loader: importlib.abc.Loader) -> None:
        self._loader = loader

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType | None:
        return self._loader.create_module(spec)

    def exec_module(self, module: ModuleType) -> None:
        self._loader.exec_module(module)
        _GymFinder.uninstall()
        _register_gym_envs()


class _GymFinder(importlib.abc.MetaPathFinder):
    """Finds gymnasium with the other finders and wraps its loader (see the module docstring)."""

    def find_spec(
        self, fullname: str, path: Any = None, target: ModuleType | None = None
    ) -> importlib.machinery.ModuleSpec | None:
        if fullname != _GYM:
            return None
        for finder in sys.meta_path:
            if finder is self or not hasattr(finder, "find_spec"):
                continue
            spec = finder.find_spec(fullname, path, target)
            if spec is not None:
                if spec.loader is not None:
                    spec.loader = _RegisterAfterExec(spec.loader)
                return spec
        return None

    @staticmethod
    def uninstall() -> None:
        sys.meta_path[:] = [f for f in sys.meta_path if not isinstance(f, _GymFinder)]


def _register_gym_envs() -> None:
    try:
        from vlmsearch.env.gym import register_envs
    except ImportError:  # pragma: no cover - a broken gymnasium install
        return
    register_envs()


def _install_gym_registration() -> None:
    if _GYM in sys.modules:
        _register_gym_envs()
    elif not any(isinstance(f, _GymFinder) for f in sys.meta_path):
        sys.meta_path.insert(0, _GymFinder())


_install_gym_registration()
