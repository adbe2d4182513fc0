"""`vlmsearch vlm ask` (one image, one interface, distributions per attribute)."""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np
import typer

from vlmsearch.cli import fail
from vlmsearch.cli.checks import check_cache, seed_option
from vlmsearch.cli.lazy import command_app
from vlmsearch.errors import ConfigError
from vlmsearch.util import read_user_bytes
from vlmsearch.vlm.base import AttributeQuery
from vlmsearch.vlm.cache import CachedBackend, ResponseCache
from vlmsearch.vlm.interfaces import get_interface
from vlmsearch.vlm.interfaces.base import INTERFACES
from vlmsearch.vlm.query import BACKENDS, QueryResult, make_backend, query_vlm
from vlmsearch.world.attributes import get_vocabulary

commands = command_app()


def _read_image(path: Path) -> np.ndarray:
    """The image as RGB, refusing (before decoding) anything larger than the server takes."""
    import warnings

    from PIL import Image, UnidentifiedImageError

    from vlmsearch.vlm.serve.request_body import MAX_IMAGE_PIXELS

    # a regular file only (a FIFO would block, /dev/zero never end), as every user file
    data = read_user_bytes(path, "image", ConfigError)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            with Image.open(io.BytesIO(data)) as im:  # reads the header only
                w, h = im.size
                if w * h > MAX_IMAGE_PIXELS or w < 1 or h < 1:
                    fail(
                        f"image {str(path)!r} is {w}x{h}; at most {MAX_IMAGE_PIXELS} pixels "
                        "(4096x4096) are accepted"
                    )
                return np.asarray(im.convert("RGB"), dtype=np.uint8)
    except (
        UnidentifiedImageError,
        OSError,
        ValueError,
        SyntaxError,
        Image.DecompressionBombError,
        Image.DecompressionBombWarning,
    ) as exc:
        fail(f"cannot read image {str(path)!r}: {' '.join(str(exc).split())[:200]}")


def _result_dict(
    result: QueryResult, attrs: list[AttributeQuery], backend: Any, image: Path, seed: int
) -> dict[str, Any]:
    dists = result.distributions
    err = result.error
    return {
        "image": str(image),
        "backend": backend.name,
        "model": backend.model,
        "interface": result.interface,
        "seed": seed,
        "distributions": None
        if dists is None
        else {
            a.name: {v: float(p) for v, p in zip(a.values, dists[a.name], strict=True)}
            for a in attrs
        },
        "argmax": None
        if dists is None
        else {a.name: a.values[int(np.argmax(dists[a.name]))] for a in attrs},
        "raw": list(result.raw),
        "error": None
        if err is None
        else {"type": type(err).__name__, "message": str(err), "raw": err.raw},
        "n_requests": result.n_requests,
        "latency_s": result.latency_s,
        "cached": result.cached,
        "usage": {
            "prompt_tokens": result.usage.prompt_tokens,
            "completion_tokens": result.usage.completion_tokens,
        },
    }


@commands.command("ask")
def ask(
    image: Path = typer.Argument(..., help="PNG (or any Pillow-readable) image of one object."),
    attribute: list[str] = typer.Option(
        [], "--attribute", "-a", help="Attribute to ask (repeatable); default: every one."
    ),
    interface: str = typer.Option(
        "direct-score", "--interface", "-i", help=f"One of: {', '.join(INTERFACES)}."
    ),
    backend: str = typer.Option("embedded", help=f"One of: {', '.join(BACKENDS)}."),
    model: str | None = typer.Option(None, help="Model name (default: the backend's)."),
    base_url: str | None = typer.Option(
        None, help="OpenAI-compatible server URL ending in /v1 (openai backend)."
    ),
    vocabulary: str = typer.Option(
        "default", help="Vocabulary: default, paper, paper4, paper5 or a .toml file."
    ),
    seed: int = seed_option(0, "Seed sent with the request (sampling)."),
    cache: Path | None = typer.Option(None, help="SQLite response cache file."),
    replay: bool = typer.Option(
        False, "--replay", help="Answer only from --cache; a miss is an error."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON."),
) -> None:
    """Ask a VLM about one image and print the distribution over each attribute's values.

    Exit code 0 when the answer parsed, 1 when the model's answer was malformed
    (the error and raw answer are printed), 2 for bad arguments.
    """
    vocab = get_vocabulary(vocabulary)
    names = attribute or list(vocab.attribute_names)
    attrs = [AttributeQuery(vocab[n].name, vocab[n].values) for n in dict.fromkeys(names)]
    itf = get_interface(interface)
    if replay and cache is None:
        fail("--replay needs --cache PATH")
    if backend not in BACKENDS:
        fail(f"unknown backend {backend!r}; known: {', '.join(BACKENDS)}")
    check_cache(cache)
    img = _read_image(image)
    if replay:
        assert cache is not None  # checked above
        # the embedded backends are cheap to build: replay under their own name and model
        ref = None if backend == "openai" else make_backend(backend)
        be: Any = CachedBackend(
            None,
            ResponseCache(cache),
            replay=True,
            name=backend if ref is None else ref.name,
            model=model or ("gpt-4o-mini" if ref is None else ref.model),
        )
    else:
        be = make_backend(backend, model=model, base_url=base_url)
        if cache is not None:
            be = CachedBackend(be, ResponseCache(cache))
    result = query_vlm(be, itf, img, attrs, seed=seed)
    out = _result_dict(result, attrs, be, image, seed)
    if as_json:
        typer.echo(json.dumps(out, indent=2))
    else:
        n = result.n_requests
        typer.echo(
            f"{itf.name} on {be.name}/{be.model}: {n} request{'s' if n != 1 else ''}, "
            f"{result.latency_s * 1e3:.1f} ms{' (cached)' if result.cached else ''}"
        )
        if result.distributions is not None:
            width = max(len(a.name) for a in attrs)
            for a in attrs:
                q = result.distributions[a.name]
                order = np.argsort(-q, kind="stable")
                cells = "  ".join(f"{a.values[i]} {q[i]:.3f}" for i in order)
                typer.echo(f"  {a.name:<{width}}  {cells}")
        else:
            assert result.error is not None
            typer.echo(f"  malformed answer ({type(result.error).__name__}): {result.error}")
        shown = result.raw if len(result.raw) <= 3 else (*result.raw[:3], "...")
        for text in shown:
            typer.echo(f"  raw: {' '.join(text.split())}")
    if result.error is not None:
        raise typer.Exit(1)
