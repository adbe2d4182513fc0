"""Options the study commands share: `--set SECTION.FIELD=VALUE` over the chosen preset.

`effective_preset` turns `--preset` and every `--set` into the one `Preset` a command runs
with (and records); `--set help` prints every key with its type and the preset's value.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import typer

from vlmsearch.config import SECTIONS, Preset, apply_overrides, get_preset
from vlmsearch.errors import ConfigError, VlmsearchError

__all__ = ["SET_HELP", "SET_OPTION", "effective_preset", "preset_keys", "sets_field"]

SET_HELP = (
    "Override one preset field: SECTION.FIELD=VALUE, repeatable, later ones win. Sections: "
    f"{', '.join(SECTIONS)} (vlm: the embedded VLM's profile and failure constants; backend: "
    "kind, model, base_url, capabilities; planner: spec), and "
    "plain `trials`; e.g. --set sensor.image_radius=0 --set vlm.persistent_rate=0.1. "
    "`--set help` lists every key with its type and the preset's value."
)

#: The `--set` option of every study command (`sets: list[str] | None = SET_OPTION`).
SET_OPTION: Any = typer.Option(None, "--set", metavar="SECTION.FIELD=VALUE", help=SET_HELP)

_HELP_WORDS = ("help", "list", "?")


def preset_keys(preset: Preset) -> list[tuple[str, str, Any]]:
    """(``SECTION.FIELD``, annotated type, value in `preset`) of every key `--set` accepts."""
    rows = []
    for section in SECTIONS:
        sub = getattr(preset, section)
        for f in dataclasses.fields(sub):
            rows.append((f"{section}.{f.name}", str(f.type), getattr(sub, f.name)))
    rows.append(("trials", "int", preset.trials))
    return rows


def _print_keys(preset: Preset) -> None:
    rows = preset_keys(preset)
    wk = max(len(k) for k, _, _ in rows)
    wt = max(len(t) for _, t, _ in rows)
    typer.echo(f"--set keys (values of preset {preset.name!r}):")
    for key, kind, value in rows:
        typer.echo(f"  {key:<{wk}}  {kind:<{wt}}  {value!r}")


def _check(preset: Preset, *, world: bool) -> None:
    """Fail now, before any file is written, on names a study would only trip over later."""
    import numpy as np

    from vlmsearch.vlm.interfaces import get_interface
    from vlmsearch.world.attributes import get_vocabulary

    get_vocabulary(preset.world.vocabulary)
    get_interface(preset.search.interface)
    from vlmsearch.planning.base import parse_planner
    from vlmsearch.vlm.query import BACKENDS

    parse_planner(preset.planner.spec)
    BACKENDS[preset.backend.kind]  # unknown: one line listing the known backends
    if preset.search.stop is not None:
        from vlmsearch.planning.stopping import make_stop_rule

        make_stop_rule(preset.search.stop, preset.search.eta)
    from vlmsearch.planning.query_policy import make_query_policy

    make_query_policy(preset.search.query_policy)
    if world:  # the grid, the candidates and the description must make an environment
        from vlmsearch.world.scenario import generate_scenario

        generate_scenario(preset.world, np.random.default_rng(0))


def effective_preset(name: str, sets: Sequence[str] | None = None, *, world: bool = True) -> Preset:
    """The preset `name` with every ``SECTION.FIELD=VALUE`` of `sets` applied and checked.

    Bad input (an unknown preset or key, a wrong type, NaN, a value the dataclass rejects,
    an unknown vocabulary or interface, and with `world` an impossible environment) raises
    a one-line `ConfigError`-family error, which the CLI reports with exit code 2. A
    ``help`` item prints the keys and exits 0.
    """
    base = get_preset(name)
    items = [str(s) for s in sets or ()]
    if any(s.strip().lower() in _HELP_WORDS for s in items):
        _print_keys(base)
        raise typer.Exit(0)
    try:
        preset = apply_overrides(base, items)
        _check(preset, world=world)
    except VlmsearchError as exc:
        msg = str(exc)
        if not items or msg.startswith("--set"):
            raise
        raise ConfigError(f"--set {' '.join(items)}: {msg}") from None
    return preset


def sets_field(sets: Sequence[str] | None, key: str) -> bool:
    """Whether some ``--set`` item names `key` (e.g. ``trials``)."""
    return any(str(s).partition("=")[0].strip() == key for s in sets or ())
