"""The held-out paraphrase set (tests/fixtures/paraphrases.tsv): the embedded parser gets
at least 95 % of it exactly right (every weight to 1e-9), and every category is covered."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest

from vlmsearch.errors import DescriptionError
from vlmsearch.world.attributes import get_vocabulary
from vlmsearch.world.parser import parse
from vlmsearch.world.vocabulary import Vocabulary

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "paraphrases.tsv"
CATEGORIES = ("synonym", "filler", "order", "negation", "disjunction", "hedge", "typo", "mixed")


def load_paraphrases(path: Path = FIXTURE) -> list[tuple[str, str, str, str]]:
    """(category, vocabulary, text, expected) rows of the fixture."""
    rows = []
    for line in path.read_text(encoding="utf-8").splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        cat, vocab, text, expected = line.split("\t")
        rows.append((cat, vocab, text, expected))
    return rows


def expected_weights(spec: str, vocab: Vocabulary) -> dict[str, dict[str, float]]:
    """The fixture's notation: "attr=v1,v2:0.25;attr2=!v3" (see the fixture's header)."""
    out: dict[str, dict[str, float]] = {}
    for part in spec.split(";"):
        attr, values = part.split("=")
        fam = vocab[attr]
        if values.startswith("!"):
            excluded = set(values[1:].split(","))
            out[attr] = {v: 1.0 for v in fam.values if v not in excluded}
            continue
        w: dict[str, float] = {}
        for item in values.split(","):
            name, _, weight = item.partition(":")
            w[name] = float(weight) if weight else 1.0
        out[attr] = {v: w[v] for v in fam.values if v in w}
    return out


def score(rows: list[tuple[str, str, str, str]]) -> tuple[list[bool], list[str]]:
    ok, misses = [], []
    for cat, vocab_name, text, spec in rows:
        vocab = get_vocabulary(vocab_name)
        want = expected_weights(spec, vocab)
        try:
            got = parse(text, vocab).description.weights()
        except DescriptionError as exc:
            got = {"error": {str(exc): 0.0}}
        same = set(got) == set(want) and all(
            set(got[a]) == set(want[a]) and all(abs(got[a][v] - want[a][v]) < 1e-9 for v in want[a])
            for a in want
        )
        ok.append(same)
        if not same:
            misses.append(f"{cat}: {text!r}: got {got}, want {want}")
    return ok, misses


def test_paraphrase_set_is_large_and_covers_every_category() -> None:
    rows = load_paraphrases()
    assert len(rows) >= 200
    counts = Counter(r[0] for r in rows)
    assert set(counts) == set(CATEGORIES)
    assert min(counts.values()) >= 10


def test_embedded_parser_gets_95_percent_exactly_right() -> None:
    rows = load_paraphrases()
    ok, misses = score(rows)
    accuracy = sum(ok) / len(ok)
    assert accuracy >= 0.95, "\n".join(misses)


@pytest.mark.parametrize("category", CATEGORIES)
def test_every_category_is_mostly_right(category: str) -> None:
    rows = [r for r in load_paraphrases() if r[0] == category]
    ok, misses = score(rows)
    assert sum(ok) / len(ok) >= 0.9, "\n".join(misses)
