"""Options of the study commands for a remote VLM: --concurrency, --rpm, --tpm, --capabilities.

Each is checked before any file is written or query sent; a bad value is one line and
exit code 2 (`--concurrency 0` or above `MAX_CONCURRENCY`, a rate that is not a finite
number > 0, an unknown capability, any of them with the in-process embedded VLM).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import typer

from vlmsearch.cli import fail
from vlmsearch.cli.checks import number

if TYPE_CHECKING:  # pragma: no cover - imported on use to keep --help fast
    from vlmsearch.config import Preset
    from vlmsearch.study.backends import BackendSpec
    from vlmsearch.study.concurrency import ClientLimits

__all__ = [
    "BACKEND_OPTION",
    "BASE_URL_OPTION",
    "CAPABILITIES_OPTION",
    "CONCURRENCY_OPTION",
    "MODEL_OPTION",
    "RPM_OPTION",
    "TPM_OPTION",
    "YES_OPTION",
    "client_limits",
    "study_backend",
]

#: `study.concurrency.MAX_CONCURRENCY`, written out so --help imports nothing heavy (a
#: test keeps the two equal).
_CAP = 256

CONCURRENCY_OPTION: Any = typer.Option(
    1,
    "--concurrency",
    help=f"Episodes (or targets) in flight at once in this process, 1 to {_CAP}; for a "
    "remote VLM, whose round trips, not the CPU, set the pace. Results do not change.",
)
RPM_OPTION: Any = typer.Option(
    None,
    "--rpm",
    callback=number(0.0, None, lo_open=True),
    help="Requests per minute this run may send (token bucket shared by its episodes; "
    "split evenly over worker processes).",
)
TPM_OPTION: Any = typer.Option(
    None,
    "--tpm",
    callback=number(0.0, None, lo_open=True),
    help="Tokens per minute this run may use (prompt + completion; shared like --rpm).",
)
CAPABILITIES_OPTION: Any = typer.Option(
    None,
    "--capabilities",
    help="What the server lacks, comma-separated: no-n, no-logprobs, no-json-schema "
    "(e.g. Ollama, llama.cpp: no-n,no-logprobs).",
)


#: The VLM options of every study command (`study_backend` reads them).
BACKEND_OPTION: Any = typer.Option(
    "embedded",
    "--backend",
    help="VLM backend: embedded (offline, default; models a chat VLM's confident mistakes), "
    "embedded-ideal (its perception alone) or openai (any OpenAI-compatible server).",
)
MODEL_OPTION: Any = typer.Option(
    None, "--model", help="Model name (openai default: gpt-4o-mini; embedded: its built-in one)."
)
BASE_URL_OPTION: Any = typer.Option(
    None,
    "--base-url",
    help="OpenAI-compatible server URL ending in /v1 (vLLM, Ollama, `vlmsearch vlm serve`).",
)
YES_OPTION: Any = typer.Option(False, "--yes", "-y", help="Do not ask before paid requests.")


def study_backend(
    backend: str,
    model: str | None,
    base_url: str | None,
    capabilities: str | None,
    yes: bool,
    what: str,
    preset: Preset | None = None,
) -> BackendSpec | None:
    """The study's VLM from the backend options, checked before any file is written.

    None when they name the default embedded VLM, so the study builds its own, as it did
    before these options (its config.json, and so its resume, unchanged). With `preset`,
    the spec carries its `vlm` section. A remote backend asks before `what` sends requests
    (``--yes`` skips the question).
    """
    from vlmsearch.cli import confirm
    from vlmsearch.cli.search import backend_spec
    from vlmsearch.study.backends import BackendSpec, build_backend
    from vlmsearch.vlm.base import is_local

    client_limits(backend, 1, None, None, capabilities)
    spec = backend_spec(backend, model, base_url, None, False, None, capabilities)
    if spec == BackendSpec():
        return None
    if not is_local(build_backend(spec)):
        typer.echo(f"{what} asks {spec.model or 'gpt-4o-mini'} at {spec.base_url}", err=True)
        confirm("Send these requests?", yes)
    return spec if preset is None else spec.for_preset(preset)


def client_limits(
    backend: str,
    concurrency: int,
    rpm: float | None,
    tpm: float | None,
    capabilities: str | None,
) -> ClientLimits:
    """The run's `ClientLimits`, after checking every client option for `backend`."""
    from vlmsearch.study.concurrency import ClientLimits, backend_options
    from vlmsearch.vlm.base import CAPABILITY_FLAGS, Capabilities, parse_capabilities

    limits = ClientLimits(concurrency, rpm, tpm)
    if capabilities is not None:
        if not capabilities.strip():
            fail("--capabilities needs at least one of " + ", ".join(CAPABILITY_FLAGS))
        parse_capabilities(capabilities, Capabilities())  # an unknown flag: one line, exit 2
    backend_options(backend, capabilities, limits)  # not for the in-process embedded VLM
    return limits
