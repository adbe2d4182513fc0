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
from vlmsearch.vlm.interfaces import get_interface
from vlmsearch.world.attributes import get_vocabulary

__all__ = [
    "FLAG_KEYS",
    "SET_HELP",
    "SET_OPTION",
    "effective_preset",
    "flag_sets",
    "preset_keys",
    "same_as",
    "sets_field",
]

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

#: Every flag that sets a preset field, and the `--set` key it is an alias of: a command
#: applies the flags it was given as these `--set` items, before the user's own `--set`
#: (which therefore wins), through the one `config.apply_overrides`, so `--horizon 3` and
#: `--set search.horizon=3` make the same preset (and config.json records it). A command
#: passes its flags by parameter name to `effective_preset` / `flag_sets`.
#: `--trials` is `trials`: a study folder's identity and a stop certificate leave the trial
#: count out (`study.store.identity`), so a folder made before, with the count only in its
#: `trials` entry, still resumes, and a rerun with more trials extends it.
FLAG_KEYS: dict[str, str] = {
    "--trials": "trials",
    "--horizon": "search.horizon",
    "--interface": "search.interface",
    "--vocabulary": "world.vocabulary",
    "--image-size": "world.image_size",
    "--description": "world.description",
    "--hard-fraction": "world.hard_fraction",
    "--planner": "planner.spec",
    # the VLM: a study's BackendSpec is then built from the preset alone (`cli.search.
    # backend_spec`), so `--backend X` and `--set backend.kind=X` write one config.json
    "--backend": "backend.kind",
    "--model": "backend.model",
    "--base-url": "backend.base_url",
    "--capabilities": "backend.capabilities",
}


def same_as(flag: str) -> str:
    """The help text's note that `flag` is its `--set` key, from `FLAG_KEYS` (so it cannot
    drift)."""
    return f"Same as --set {FLAG_KEYS[flag]}=VALUE."


def flag_sets(flags: dict[str, Any]) -> list[str]:
    """The ``KEY=VALUE`` items for the given flags (parameter name -> value; None = not given).

    A name that is not in `FLAG_KEYS` is a programming error (KeyError), not a user's.
    """
    items = []
    for name, value in flags.items():
        if value is not None:
            items.append(f"{FLAG_KEYS['--' + name.replace('_', '-')]}={value}")
    return items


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
    if world:  # the map, the grid, the candidates and the description must make a world
        from vlmsearch.world.simulator import make_world

        make_world(preset, 0).close()  # miniworld: the 3d extra and EGL must load here


def effective_preset(
    name: str, sets: Sequence[str] | None = None, *, world: bool = True, **flags: Any
) -> Preset:
    """The preset `name` with the `flags` (see `FLAG_KEYS`), then every ``SECTION.FIELD=VALUE``
    of `sets`, applied and checked.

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
    given = {k: v for k, v in flags.items() if v is not None}
    flag_items = flag_sets(given)
    try:
        # one application, so a flag and a --set complete each other as two --set items
        # would (`--base-url URL --set backend.kind=openai`); the --set items still win
        preset: Preset | None = apply_overrides(base, flag_items + items)
    except VlmsearchError:
        preset = None
    _check_flags(base, flag_items, given, preset)
    try:
        if preset is None:  # the flags are fine (checked above): a --set item is wrong
            preset = apply_overrides(apply_overrides(base, flag_items), items)
        _check(preset, world=world)
    except VlmsearchError as exc:
        msg = str(exc)
        if not items or msg.startswith("--set"):
            raise
        raise ConfigError(f"--set {' '.join(items)}: {msg}") from None
    return preset


def _check_flags(
    base: Preset, flag_items: list[str], given: dict[str, Any], preset: Preset | None
) -> None:
    """Raise a mistake in the flags alone, naming the flags the user typed, not their keys.

    `preset` is the preset with the flags and the --set items (None: they fail together).
    A flag that is wrong only without some --set item is not a mistake (the --set made it
    right), nor a vocabulary or interface that a --set replaced.
    """
    if not given:
        return
    caps = given.get("capabilities")
    if caps is not None and not str(caps).strip():  # what to give, not just "a value"
        from vlmsearch.vlm.base import CAPABILITY_FLAGS

        raise ConfigError("--capabilities needs at least one of " + ", ".join(CAPABILITY_FLAGS))
    shown = " ".join(f"--{k.replace('_', '-')} {v}" for k, v in given.items())
    try:
        alone = apply_overrides(base, flag_items)
    except VlmsearchError as exc:
        if preset is not None:  # a --set item completed the flags
            return
        raise ConfigError(f"{shown}: {_without_key(str(exc))}") from None
    for name, value_of, lookup in (
        ("vocabulary", lambda p: p.world.vocabulary, get_vocabulary),
        ("interface", lambda p: p.search.interface, get_interface),
    ):  # their own message, not one about a later --set
        if name in given and (preset is None or value_of(preset) == value_of(alone)):
            lookup(value_of(alone))


def _without_key(msg: str) -> str:
    """A `--set KEY=VALUE: ...` message without its --set prefix (the flag is shown instead)."""
    head, sep, rest = msg.partition(": ")
    return rest if sep and head.startswith("--set ") else msg


def sets_field(sets: Sequence[str] | None, key: str) -> bool:
    """Whether some ``--set`` item names `key` (e.g. ``trials``)."""
    return any(str(s).partition("=")[0].strip() == key for s in sets or ())
