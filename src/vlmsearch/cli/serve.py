"""`vlmsearch vlm serve`: the embedded VLM as an OpenAI-compatible chat-completions server."""

from __future__ import annotations

import ipaddress
import socket

import typer

from vlmsearch.cli import fail
from vlmsearch.cli.checks import number
from vlmsearch.cli.lazy import command_app

commands = command_app()


def is_loopback(host: str) -> bool:
    """True for localhost and loopback addresses (127.0.0.0/8, ::1)."""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


@commands.command("serve")
def serve(
    host: str = typer.Option("127.0.0.1", help="Address to bind (loopback unless --allow-remote)."),
    port: int = typer.Option(8000, min=1, max=65535, help="TCP port."),
    max_body_mb: float = typer.Option(
        8.0,
        callback=number(0.001, 1024.0),
        help="Largest request body accepted, in MiB, in [0.001, 1024] (else HTTP 413).",
    ),
    allow_remote: bool = typer.Option(
        False, "--allow-remote", help="Allow binding a non-loopback address (no authentication!)."
    ),
    model_name: str | None = typer.Option(
        None, help="Model id reported by /v1/models and in answers (default: the backend's)."
    ),
    log_level: str = typer.Option("info", help="uvicorn log level (debug, info, warning, error)."),
    vocabulary: list[str] | None = typer.Option(
        None, help="Vocabulary file (.toml) whose colours the served VLM should know; repeatable."
    ),
    latency_ms: float = typer.Option(
        0.0,
        callback=number(0.0, 600_000.0),
        help="Hold every answer this many ms, as a hosted VLM takes (e.g. 500).",
    ),
    jitter_ms: float = typer.Option(
        0.0,
        callback=number(0.0, 600_000.0),
        help="Add a uniform draw in [-J, +J] ms to each answer's latency (seeded).",
    ),
    rpm: float | None = typer.Option(
        None,
        callback=number(0.0, None, lo_open=True),
        help="Answer 429 with Retry-After past this many requests per minute.",
    ),
    seed: int = typer.Option(0, min=0, help="Seed of the latency jitter."),
    preset: str | None = typer.Option(
        None,
        help="Serve this preset's embedded VLM (its vlm section), the one a study with "
        "--preset asks in-process (default: the embedded VLM's own defaults).",
    ),
) -> None:
    """Serve the embedded VLM at http://HOST:PORT/v1 (POST /chat/completions, GET /models).

    It also answers description-parser requests (`vlmsearch vlm parse --parser llm`) and
    family proposals, the latter with a deterministic stand-in for an LLM (a built-in table
    of common families: size, material, finish, part colours; docs/descriptions.md).
    With --latency-ms, --jitter-ms and --rpm it behaves like a hosted provider: slow
    answers and 429 ``rate_limit_exceeded`` with Retry-After past the rate (benchmarks,
    tests of a client's concurrency and rate limiting).
    """
    if not is_loopback(host) and not allow_remote:
        fail(
            f"refusing to bind non-loopback host {host!r}: the server has no authentication; "
            "pass --allow-remote to do it anyway"
        )
    from vlmsearch.world.attributes import get_vocabulary

    for v in vocabulary or ():
        get_vocabulary(v)  # teaches the embedded VLM the file's colours (bad file: exit 2)
    if log_level not in ("critical", "error", "warning", "info", "debug", "trace"):
        fail(f"unknown log level {log_level!r}")
    try:
        import uvicorn

        from vlmsearch.vlm.serve.server import create_app, set_nodelay
    except ImportError:
        fail("serve needs FastAPI and uvicorn: pip install 'vlmsearch[server]'")
        return
    backend = None
    if preset is not None:
        from vlmsearch.config import get_preset
        from vlmsearch.vlm.query import preset_backend

        backend = preset_backend(get_preset(preset).vlm)  # the VLM the preset's studies run
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    set_nodelay(sock)
    try:
        # Bind here so a taken port or a bad address is a one-line error, not a log dump.
        sock.bind((host.strip("[]"), port))
    except (OSError, OverflowError) as exc:
        sock.close()
        fail(f"cannot bind {host}:{port}: {getattr(exc, 'strerror', None) or exc}")
        return
    from vlmsearch.vlm.serve.provider_sim import ProviderSim

    provider = None
    if latency_ms > 0 or jitter_ms > 0 or rpm is not None:
        provider = ProviderSim(latency_ms / 1000.0, jitter_ms / 1000.0, rpm, seed=seed)
    application = create_app(
        backend,
        max_body_bytes=int(max_body_mb * 1024 * 1024),
        model_name=model_name,
        provider=provider,
    )
    shown = f"[{host}]" if family == socket.AF_INET6 else host
    typer.echo(f"serving {model_name or 'the embedded VLM'} at http://{shown}:{port}/v1", err=True)
    config = uvicorn.Config(application, log_level=log_level, lifespan="off")
    try:
        uvicorn.Server(config).run(sockets=[sock])
    finally:
        sock.close()
