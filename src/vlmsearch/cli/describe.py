"""`vlmsearch vlm parse`: read a free-form target description into per-attribute value weights.

With ``--parser llm`` a description with words the vocabulary lacks ("the small wooden box
with a red lid") gets families proposed for them (`vlm.family_proposal`), printed, and with
``--write-vocabulary FILE`` written as a vocabulary file the embedded parser then reads the
description with.

Also the helper every command that takes a description uses (`read_description`): it
parses once, prints the parser's notes (typo readings, with --lenient the dropped words)
on stderr and returns the text to put into the preset.
"""

from __future__ import annotations

import json
from pathlib import Path

import typer

from vlmsearch.cli import confirm, fail
from vlmsearch.cli.lazy import command_app
from vlmsearch.world.attributes import get_vocabulary
from vlmsearch.world.parser import (
    DescriptionParser,
    EmbeddedParser,
    ParsedDescription,
    parse,
    unknown_words,
)
from vlmsearch.world.vocabulary import Vocabulary

commands = command_app()


LENIENT_HELP = "Drop unknown words from the description (with a warning) instead of failing."
VOCABULARY_HELP = "Vocabulary: default, paper, paper4, paper5 or a vocabulary file (.toml)."


def _warn(parsed: ParsedDescription) -> None:
    for note in parsed.warnings:
        typer.echo(f"warning: {note}", err=True)


def read_description(text: str, vocabulary: str, lenient: bool) -> str:
    """Parse `text` (errors: one line, exit 2) and return what the preset should hold.

    Unchanged unless `lenient` dropped words: then the words the parser kept (typos read
    as the known words), which parse to the same description.
    """
    parsed = parse(text, get_vocabulary(vocabulary), lenient=lenient)
    _warn(parsed)
    return parsed.kept if lenient and parsed.warnings else text


def _check_embedded(parsed: ParsedDescription, vocabulary: Vocabulary) -> None:
    """Warn when the embedded parser reads the text differently over the proposed families."""
    from vlmsearch.errors import DescriptionError

    try:
        embedded = parse(parsed.text, vocabulary).description
    except DescriptionError as exc:
        typer.echo(
            f"warning: the embedded parser cannot read it with these families: {exc}", err=True
        )
        return
    if embedded != parsed.description:
        typer.echo(
            f"warning: the embedded parser reads it as {embedded.text()!r} with these families",
            err=True,
        )


@commands.command("parse")
def parse_cmd(
    description: str = typer.Argument(..., help='Free-form description, e.g. "a reddish star".'),
    parser: str = typer.Option("embedded", help="embedded (deterministic, default) or llm."),
    vocabulary: str = typer.Option("default", help=VOCABULARY_HELP),
    lenient: bool = typer.Option(False, help=LENIENT_HELP),
    model: str = typer.Option("gpt-4o-mini", help="Model of the LLM parser."),
    base_url: str | None = typer.Option(
        None, help="OpenAI-compatible server URL of the LLM parser (default: api.openai.com)."
    ),
    write_vocabulary: Path | None = typer.Option(
        None,
        "--write-vocabulary",
        help="With --parser llm: write the vocabulary, with the families proposed for the "
        "description's unknown words, to this TOML file (load it with --vocabulary FILE).",
    ),
    force: bool = typer.Option(False, "--force", help="Let --write-vocabulary overwrite a file."),
    yes: bool = typer.Option(False, "--yes", "-y", help="Do not ask before a paid request."),
    as_json: bool = typer.Option(False, "--json", help="Print the weights as one JSON object."),
) -> None:
    """Parse a description and print the acceptable values of every attribute it names.

    With --parser llm, words the vocabulary lacks get attribute families proposed by the
    model ("small" -> size, "wooden" -> material, "red lid" -> lid colour), checked
    against a JSON schema and the vocabulary rules, printed, and with --write-vocabulary
    written as a vocabulary file.
    """
    vocab = get_vocabulary(vocabulary)
    if write_vocabulary is not None and parser != "llm":
        fail("--write-vocabulary needs --parser llm (the LLM proposes the families)")
    if force and write_vocabulary is None:
        fail("--force applies to --write-vocabulary only")
    if write_vocabulary is not None and write_vocabulary.exists() and not force:
        fail(f"refusing to overwrite {str(write_vocabulary)!r}: it exists (--force overwrites)")
    chosen: DescriptionParser
    proposed: dict[str, list[str]] | None = None  # None: no proposal was asked
    unknown: tuple[str, ...] = ()
    written = vocab
    if parser == "embedded":
        chosen = EmbeddedParser(lenient=lenient)
        result = chosen.parse(description, vocab)
    elif parser == "llm":
        if lenient:
            fail("--lenient applies to the embedded parser only")
        from vlmsearch.vlm.description_llm import LLMDescriptionParser
        from vlmsearch.vlm.family_proposal import propose_families
        from vlmsearch.vlm.query import make_backend

        if base_url is None:
            confirm(f"send the description to api.openai.com ({model}, paid)?", yes)
        backend = make_backend("openai", model=model, base_url=base_url)
        unknown = unknown_words(description, vocab)
        if unknown:
            name = write_vocabulary.stem if write_vocabulary is not None else None
            proposal = propose_families(backend, description, vocab, name=name)
            result, written = proposal.parsed, proposal.vocabulary
            proposed = {f.name: list(f.values) for f in proposal.families}
            _check_embedded(result, written)
        else:
            result = LLMDescriptionParser(backend).parse(description, vocab)
    else:
        fail(f"unknown parser {parser!r}; known: embedded, llm")
    _warn(result)
    if write_vocabulary is not None:
        from vlmsearch.world.vocabulary_toml import write_vocabulary_file

        shown = description if len(description) <= 120 else description[:120] + "..."
        header = (
            f"Vocabulary {vocab.name!r} with the families proposed for {shown!r}\n"
            "(vlmsearch vlm parse --parser llm --write-vocabulary); load with --vocabulary."
        )
        write_vocabulary_file(written, write_vocabulary, force=force, header=header)
    if as_json:
        out = result.to_dict()
        if parser == "llm":
            out["proposed_families"] = proposed or {}
        if write_vocabulary is not None:
            out["vocabulary_file"] = str(write_vocabulary)
        typer.echo(json.dumps(out))
        return
    lacked = ", ".join(repr(w) for w in unknown)
    if proposed:
        typer.echo(f"proposed families (the vocabulary lacks {lacked}):")
        for fam, values in proposed.items():
            typer.echo(f"  {fam}: {', '.join(values)}")
    elif proposed is not None:
        typer.echo(f"no families proposed by the model (the vocabulary lacks {lacked})")
    elif parser == "llm":
        typer.echo("no families proposed: the vocabulary covers every word")
    typer.echo(f"{description!r} -> {result.description.text()}")
    for attr, weights in result.description.weights().items():
        typer.echo(f"  {attr}: " + ", ".join(f"{v} {w:.2f}" for v, w in weights.items()))
    if write_vocabulary is not None:
        typer.echo(
            f"wrote {write_vocabulary} ({len(written.families)} families: "
            f"{', '.join(written.attribute_names)}); use --vocabulary {write_vocabulary}"
        )
