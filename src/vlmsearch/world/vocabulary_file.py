"""Vocabulary files (TOML): attribute families, values, synonyms and colour sRGB, checked.

One table per attribute family, in the order the arrays use, each with ``values``
(ordered), optional ``synonyms`` (value -> words) and, for colours, ``rgb`` (value ->
``[r, g, b]`` or ``"#rrggbb"``). Any family name is allowed (``size``, ``material``,
``"lid colour"``), from one family up to `MAX_FAMILIES`, each with 2 to `MAX_VALUES`
values. The families the synthetic renderer draws (`DRAWABLE`: colour, shape, pattern,
size, outline) have their values checked against what it can draw; any other family is
data the renderer does not show (`undrawn_families`): a real VLM is asked about it by name
and values, the embedded VLM refuses it (`vlm.embedded.model.check_perceivable`). A drawn family
the vocabulary lacks is drawn at its default (`render.DEFAULT_APPEARANCE`), the same for
every object. The built-in vocabularies are such files in the package
(``world/vocabularies``). Every mistake raises `DescriptionError` with one line; loading a
file registers its colours (`colors.register_colors`) so the renderer and the embedded VLM
know them.
"""

from __future__ import annotations

import itertools
import re
import tomllib
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

from vlmsearch.errors import DescriptionError
from vlmsearch.util import read_user_text
from vlmsearch.world.colors import (
    COLOR_RGB,
    MIN_CHROMA,
    MIN_HUE_SEPARATION_DEG,
    chroma_of,
    color_hue_deg,
    register_colors,
)
from vlmsearch.world.render import OUTLINES, PATTERNS, SHAPES, SIZES
from vlmsearch.world.vocabulary import (
    MAX_FAMILIES,
    MAX_VALUES,
    AttributeFamily,
    Vocabulary,
)

__all__ = [
    "BUILTIN_VOCABULARIES",
    "DRAWABLE",
    "builtin_vocabulary",
    "load_vocabulary_file",
    "undrawn_families",
    "vocabulary_from_toml",
]

#: The built-in vocabulary files shipped in the package: the paper's three families, the
#: default six-colour one, the paper's plus size (``paper4``) and outline (``paper5``), and
#: the 3D world's colours x kinds (``3d``, docs/world3d_perception.md).
BUILTIN_VOCABULARIES = ("default", "paper", "paper4", "paper5", "3d")
#: What the renderer can draw, per attribute family (None: any value, colours need an sRGB).
DRAWABLE: dict[str, tuple[str, ...] | None] = {
    "color": None,
    "shape": tuple(SHAPES),
    "pattern": tuple(PATTERNS),
    "size": tuple(SIZES),
    "outline": tuple(OUTLINES),
}


def undrawn_families(vocabulary: Vocabulary) -> tuple[str, ...]:
    """The vocabulary's families the synthetic renderer does not draw (not in `DRAWABLE`)."""
    return tuple(f.name for f in vocabulary if f.name not in DRAWABLE)


_WORD = re.compile(r"^[a-z0-9][a-z0-9 '\-]*$")
_HEX = re.compile(r"^#([0-9a-fA-F]{6})$")


def _rgb(value: object, where: str) -> tuple[int, int, int]:
    """An sRGB triple from ``[r, g, b]`` (ints 0-255) or ``"#rrggbb"``."""
    if isinstance(value, str):
        m = _HEX.match(value.strip())
        if m:
            h = m.group(1)
            return (int(h[0:2], 16), int(h[2:4], 16), int(h[4:6], 16))
    elif (
        isinstance(value, list)
        and len(value) == 3
        and all(isinstance(c, int) and not isinstance(c, bool) and 0 <= c <= 255 for c in value)
    ):
        return (int(value[0]), int(value[1]), int(value[2]))
    raise DescriptionError(
        f"invalid colour {value!r} for {where}: want [r, g, b] with integers 0-255 or '#rrggbb'"
    )


def _word(raw: object, where: str) -> str:
    if not isinstance(raw, str) or not _WORD.match(raw.strip().lower()):
        raise DescriptionError(f"bad word {raw!r} in {where}: want letters, digits, '-' or ' '")
    return " ".join(raw.strip().lower().split())


def _family(name: str, table: object, source: str) -> AttributeFamily:
    where = f"{source} [{name}]"
    if not isinstance(table, Mapping):
        raise DescriptionError(f"{where} must be a table with 'values'")
    unknown = sorted(set(table) - {"values", "synonyms", "rgb"})
    if unknown:
        raise DescriptionError(f"{where}: unknown key {unknown[0]!r} (want values, synonyms, rgb)")
    raw_values = table.get("values")
    if not isinstance(raw_values, list) or not raw_values:
        raise DescriptionError(f"{where}: attribute {name!r} is empty (give a 'values' list)")
    values = [_word(v, where) for v in raw_values]
    for a, b in itertools.combinations(values, 2):
        if a == b:
            raise DescriptionError(f"{where}: duplicate value {a!r}")
    if len(values) < 2:
        raise DescriptionError(f"{where}: attribute {name!r} needs at least two values")
    if len(values) > MAX_VALUES:
        raise DescriptionError(
            f"{where}: attribute {name!r} has {len(values)} values; at most {MAX_VALUES}"
        )
    drawable = DRAWABLE.get(name)
    if drawable is not None:
        for v in values:
            if v not in drawable:
                raise DescriptionError(
                    f"{where}: the renderer cannot draw {name} {v!r}; it draws "
                    f"{', '.join(drawable)}"
                )
    rgb: list[tuple[str, tuple[int, int, int]]] = []
    raw_rgb = table.get("rgb", {})
    if not isinstance(raw_rgb, Mapping):
        raise DescriptionError(f"{where}: 'rgb' must be a table value -> [r, g, b]")
    if raw_rgb and name != "color":
        raise DescriptionError(f"{where}: only colours take an 'rgb'")
    for key in raw_rgb:
        if key not in values:
            raise DescriptionError(f"{where}: rgb for {key!r}, which is not one of its values")
    if name == "color":
        for v in values:
            if v in raw_rgb:
                rgb.append((v, _rgb(raw_rgb[v], f"{name} {v!r}")))
            elif v in COLOR_RGB:
                rgb.append((v, COLOR_RGB[v]))
            else:
                raise DescriptionError(f"{where}: colour {v!r} needs an sRGB ('rgb' table)")
        _check_colours(rgb, where)
    raw_syn = table.get("synonyms", {})
    if not isinstance(raw_syn, Mapping):
        raise DescriptionError(f"{where}: 'synonyms' must be a table value -> [words]")
    synonyms: list[tuple[str, tuple[str, ...]]] = []
    for key, words in raw_syn.items():
        if key not in values:
            raise DescriptionError(f"{where}: synonyms for {key!r}, which is not one of its values")
        if not isinstance(words, list):
            raise DescriptionError(f"{where}: synonyms of {key!r} must be a list of words")
        clean = tuple(dict.fromkeys(_word(w, where) for w in words))
        for w in clean:
            if w in values:
                raise DescriptionError(f"{where}: synonym {w!r} of {key!r} is itself a value")
        synonyms.append((key, clean))
    return AttributeFamily(name, tuple(values), tuple(synonyms), tuple(rgb))


def _check_colours(rgb: list[tuple[str, tuple[int, int, int]]], where: str) -> None:
    for v, c in rgb:
        if chroma_of(c) < MIN_CHROMA:
            raise DescriptionError(
                f"{where}: invalid colour {v!r} {c}: too grey (chroma {chroma_of(c):.0f} < "
                f"{MIN_CHROMA:.0f}); the embedded VLM finds objects and reads colour by hue"
            )
    for (a, ca), (b, cb) in itertools.combinations(rgb, 2):
        gap = abs((color_hue_deg(ca) - color_hue_deg(cb) + 180.0) % 360.0 - 180.0)
        if gap < MIN_HUE_SEPARATION_DEG:
            raise DescriptionError(
                f"{where}: colours {a!r} and {b!r} are {gap:.1f} deg apart in hue "
                f"(< {MIN_HUE_SEPARATION_DEG:.0f}); the embedded VLM tells colours by hue"
            )


def vocabulary_from_toml(data: Mapping[str, Any], name: str, source: str) -> Vocabulary:
    """A checked `Vocabulary` from parsed TOML (`source` names the file in messages)."""
    families = []
    for key, table in data.items():
        if key == "name":
            continue
        fam_name = str(key)
        if not _WORD.match(fam_name) or fam_name != " ".join(fam_name.split()):
            raise DescriptionError(
                f"{source}: bad attribute name {fam_name!r}: want lower-case letters, digits, "
                "'-' or single spaces"
            )
        families.append(_family(fam_name, table, source))
    if not families:
        raise DescriptionError(f"{source}: a vocabulary needs at least one attribute family")
    if len(families) > MAX_FAMILIES:
        raise DescriptionError(
            f"{source}: {len(families)} attribute families; at most {MAX_FAMILIES}"
        )
    names = {f.name for f in families}
    for fam in families:
        for w in (*fam.values, *(s for _, ws in fam.synonyms for s in ws)):
            if w in names and w != fam.name:
                raise DescriptionError(
                    f"{source}: word {w!r} of attribute {fam.name!r} is the name of another "
                    "attribute"
                )
    words: dict[str, str] = {}
    for fam in families:
        for w in (*fam.values, *(s for _, ws in fam.synonyms for s in ws)):
            if words.get(w, fam.name) != fam.name:
                raise DescriptionError(
                    f"{source}: word {w!r} belongs to two attributes ({words[w]}, {fam.name})"
                )
            words[w] = fam.name
    return Vocabulary(name, tuple(families))


#: The largest vocabulary file read: the shipped ones are ~2 kB; a megabyte holds
#: thousands of values, and nothing larger is a vocabulary anyone wrote by hand.
MAX_VOCABULARY_BYTES = 2**20


def _read(text: str, source: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DescriptionError(f"cannot read vocabulary {source}: {exc}") from None
    except (ValueError, RecursionError) as exc:  # an integer past the digit limit, deep nesting
        raise DescriptionError(f"cannot read vocabulary {source}: {type(exc).__name__}") from None


def builtin_vocabulary(name: str) -> Vocabulary:
    """A vocabulary file shipped in the package (`BUILTIN_VOCABULARIES`)."""
    text = resources.files("vlmsearch.world").joinpath(f"vocabularies/{name}.toml").read_text()
    return vocabulary_from_toml(_read(text, f"{name}.toml"), name, f"{name}.toml")


def load_vocabulary_file(path: str | Path) -> Vocabulary:
    """Read and check a user vocabulary file; its colours are registered (renderer, VLM).

    The vocabulary's name is the path as given, so ``world.vocabulary=<path>`` and
    `get_vocabulary(vocabulary.name)` name the same file.
    """
    text = read_user_text(path, "vocabulary file", DescriptionError, max_bytes=MAX_VOCABULARY_BYTES)
    vocab = vocabulary_from_toml(_read(text, str(path)), str(path), str(path))
    if "color" in vocab.attribute_names:
        register_colors(dict(vocab["color"].rgb))
    return vocab
