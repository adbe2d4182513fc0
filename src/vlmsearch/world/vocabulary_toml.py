"""Vocabularies written as TOML files: the inverse of `vocabulary_file.vocabulary_from_toml`.

`vocabulary_to_data` gives the table `vocabulary_from_toml` reads (one table per family, in
array order, with ``values``, ``synonyms`` and, for colours, ``rgb``); `vocabulary_to_toml`
writes it with `tomli_w` (quoting keys such as ``"lid colour"`` and escaping strings is its
job, not ours); `write_vocabulary_file` puts it in a file, refusing to overwrite one unless
told. The text round-trips: ``vocabulary_from_toml(tomllib.loads(vocabulary_to_toml(v)),
v.name, ...)`` is `v` with its synonyms and colour sRGB, and every written text is read
back and compared before it is returned, so a file written here always loads.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import tomli_w

from vlmsearch.errors import DescriptionError
from vlmsearch.world.colors import color_rgb
from vlmsearch.world.vocabulary import Vocabulary
from vlmsearch.world.vocabulary_file import vocabulary_from_toml

__all__ = [
    "same_vocabulary",
    "vocabulary_to_data",
    "vocabulary_to_toml",
    "write_vocabulary_file",
]


def vocabulary_to_data(vocabulary: Vocabulary, *, name: str | None = None) -> dict[str, Any]:
    """The TOML table of `vocabulary` (``name`` first, then one table per family).

    A colour family's ``rgb`` lists every value (its own sRGB, else the registered one) as
    ``"#rrggbb"``, so the file does not depend on the colours a later process knows. Raises
    `DescriptionError` for what a file cannot hold: a family called ``name`` (the file's
    name key) or an ``rgb`` on a family other than ``color``.
    """
    data: dict[str, Any] = {"name": name if name is not None else vocabulary.name}
    for fam in vocabulary:
        if fam.name == "name":
            raise DescriptionError("a vocabulary file cannot hold a family called 'name'")
        if fam.rgb and fam.name != "color":
            raise DescriptionError(f"family {fam.name!r}: only colours take an 'rgb'")
        table: dict[str, Any] = {"values": list(fam.values)}
        if fam.name == "color":
            own = dict(fam.rgb)
            rgb = {v: own.get(v) or color_rgb(v) for v in fam.values}
            table["rgb"] = {v: "#{:02x}{:02x}{:02x}".format(*c) for v, c in rgb.items() if c}
        if fam.synonyms:
            table["synonyms"] = {v: list(words) for v, words in fam.synonyms}
        data[fam.name] = table
    return data


def same_vocabulary(a: Vocabulary, b: Vocabulary) -> bool:
    """Equal names and families, synonyms and sRGB included (`Vocabulary.__eq__` skips them)."""
    return a == b and all(
        fa.synonyms == fb.synonyms and fa.rgb == fb.rgb for fa, fb in zip(a, b, strict=True)
    )


def vocabulary_to_toml(
    vocabulary: Vocabulary, *, name: str | None = None, header: str | None = None
) -> str:
    """`vocabulary` as the text of a vocabulary file; `header` becomes ``#`` comment lines.

    The text is read back through `vocabulary_from_toml` and compared (`same_vocabulary`)
    before it is returned: a vocabulary a file cannot express raises `DescriptionError`.
    """
    data = vocabulary_to_data(vocabulary, name=name)
    text = tomli_w.dumps(data)
    if header:
        text = "".join(f"# {line}".rstrip() + "\n" for line in header.splitlines()) + text
    back = vocabulary_from_toml(tomllib.loads(text), vocabulary.name, "the written vocabulary")
    if not same_vocabulary(back, vocabulary):  # pragma: no cover - a bug, not a user mistake
        raise DescriptionError(f"vocabulary {vocabulary.name!r} does not round-trip through TOML")
    return text


def write_vocabulary_file(
    vocabulary: Vocabulary,
    path: str | Path,
    *,
    force: bool = False,
    name: str | None = None,
    header: str | None = None,
) -> Path:
    """Write `vocabulary` to `path` (`vocabulary_to_toml`); an existing file only if `force`.

    Without `force` the file is created exclusively, so a file that appeared meanwhile is
    not overwritten either. Errors are `DescriptionError` with one line.
    """
    p = Path(path)
    text = vocabulary_to_toml(vocabulary, name=name, header=header)
    try:
        with p.open("w" if force else "x", encoding="utf-8") as fh:
            fh.write(text)
    except FileExistsError:
        raise DescriptionError(f"refusing to overwrite {str(p)!r}: the file exists") from None
    except OSError as exc:
        raise DescriptionError(
            f"cannot write vocabulary {str(p)!r}: {exc.strerror or exc}"
        ) from None
    return p
