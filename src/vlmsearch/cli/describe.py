"""`vlmsearch vlm parse`: read a free-form target description into per-attribute value weights.

Also the helper every command that takes a description uses (`read_description`): it
parses once, prints the parser's notes (typo readings, with --lenient the dropped words)
on stderr and returns the text to put into the preset.
"""

from __future__ import annotations

import typer

from vlmsearch.cli import confirm, fail
from vlmsearch.cli.lazy import command_app
from vlmsearch.world.attributes import get_vocabulary
from vlmsearch.world.parser import DescriptionParser, EmbeddedParser, ParsedDescription, parse

commands = command_app()


LENIENT_HELP = "Drop unknown words from the description (with a warning) instead of failing."
VOCABULARY_HELP = "Vocabulary: default, paper, or a vocabulary file (.toml)."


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
    yes: bool = typer.Option(False, "--yes", "-y", help="Do not ask before a paid request."),
    as_json: bool = typer.Option(False, "--json", help="Print the weights as one JSON object."),
) -> None:
    """Parse a description and print the acceptable values of every attribute it names."""
    vocab = get_vocabulary(vocabulary)
    chosen: DescriptionParser
    if parser == "embedded":
        chosen = EmbeddedParser(lenient=lenient)
    elif parser == "llm":
        if lenient:
            fail("--lenient applies to the embedded parser only")
        from vlmsearch.vlm.description_llm import LLMDescriptionParser
        from vlmsearch.vlm.query import make_backend

        if base_url is None:
            confirm(f"send the description to api.openai.com ({model}, paid)?", yes)
        chosen = LLMDescriptionParser(make_backend("openai", model=model, base_url=base_url))
    else:
        fail(f"unknown parser {parser!r}; known: embedded, llm")
    result = chosen.parse(description, vocab)
    _warn(result)
    if as_json:
        typer.echo(result.to_json())
        return
    typer.echo(f"{description!r} -> {result.description.text()}")
    for attr, weights in result.description.weights().items():
        typer.echo(f"  {attr}: " + ", ".join(f"{v} {w:.2f}" for v, w in weights.items()))
