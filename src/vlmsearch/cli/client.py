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
from vlmsearch.cli.options import same_as

if TYPE_CHECKING:  # pragma: no cover - imported on use to keep --help fast
    from vlmsearch.config import Preset
    from vlmsearch.study.backends import BackendSpec
    from vlmsearch.study.concurrency import ClientLimits

__all__ = [
    "BACKEND_HELP",
    "BACKEND_OPTION",
    "BASE_URL_HELP",
    "BASE_URL_OPTION",
    "CAPABILITIES_OPTION",
    "CONCURRENCY_OPTION",
    "MODEL_HELP",
    "MODEL_OPTION",
    "RPM_OPTION",
    "SAVE_TRACES_OPTION",
    "TPM_OPTION",
    "YES_OPTION",
    "client_limits",
    "confirm_remote",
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
#: --save-traces of every study that runs trials (one JSON-lines trace per trial).
SAVE_TRACES_OPTION: Any = typer.Option(False, help="Write one JSON-lines trace per trial.")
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
    "(e.g. Ollama, llama.cpp: no-n,no-logprobs). " + same_as("--capabilities"),
)


#: The VLM options of every study command: aliases of the preset's `backend.*` keys
#: (`options.FLAG_KEYS`), None = the preset's, so a `--set backend.kind=...` is not overridden.
BACKEND_HELP = (
    "VLM backend (default: the preset's, embedded): embedded (offline; models a chat VLM's "
    "confident mistakes), embedded-ideal (its perception alone) or openai (any "
    "OpenAI-compatible server; the key from $OPENAI_API_KEY). " + same_as("--backend")
)
MODEL_HELP = (
    "Model name (default: the preset's; openai: gpt-4o-mini; embedded: its built-in one). "
    + same_as("--model")
)
BASE_URL_HELP = (
    "OpenAI-compatible server URL ending in /v1 (vLLM, Ollama, `vlmsearch vlm serve`). "
    + same_as("--base-url")
)
BACKEND_OPTION: Any = typer.Option(None, "--backend", help=BACKEND_HELP)
MODEL_OPTION: Any = typer.Option(None, "--model", help=MODEL_HELP)
BASE_URL_OPTION: Any = typer.Option(None, "--base-url", help=BASE_URL_HELP)
YES_OPTION: Any = typer.Option(False, "--yes", "-y", help="Do not ask before paid requests.")


def study_backend(
    preset: Preset, yes: bool, what: str, *, with_vlm: bool = True
) -> BackendSpec | None:
    """The study's VLM: `preset`'s `backend` section (where --backend, --model, --base-url
    and --capabilities have gone, `options.FLAG_KEYS`), checked before any file is written.

    None when it is the default embedded VLM, so the study builds its own, as it did
    before these options (its config.json, and so its resume, unchanged). With `with_vlm`
    the spec carries the preset's `vlm` section too. A remote backend asks before `what`
    sends requests (``--yes`` skips the question).
    """
    from vlmsearch.cli.search import backend_spec
    from vlmsearch.config import BackendConfig
    from vlmsearch.study.backends import build_backend
    from vlmsearch.vlm.base import is_local

    b = preset.backend
    client_limits(b.kind, 1, None, None, b.capabilities)
    if b == BackendConfig():
        return None
    spec = backend_spec(preset, None, False, with_vlm=with_vlm)
    if not is_local(build_backend(spec)):
        _ask(what, spec.model, spec.base_url, yes)
    return spec


def confirm_remote(preset: Preset, yes: bool, what: str) -> None:
    """Ask before `what` sends requests to `preset`'s VLM when it is remote (not the
    in-process embedded ones); ``--yes`` skips the question. The key stays in the
    environment ($OPENAI_API_KEY), never in the preset."""
    from vlmsearch.config import IN_PROCESS_BACKENDS

    b = preset.backend
    client_limits(b.kind, 1, None, None, b.capabilities)
    if b.kind in IN_PROCESS_BACKENDS:
        return
    base_url = b.base_url
    if b.kind == "openai":
        from vlmsearch.vlm.client.openai_backend import resolve_base_url

        base_url = resolve_base_url(base_url)
    _ask(what, b.model, base_url, yes)


def _ask(what: str, model: str | None, base_url: str | None, yes: bool) -> None:
    from vlmsearch.cli import confirm

    typer.echo(f"{what} asks {model or 'gpt-4o-mini'} at {base_url}", err=True)
    confirm("Send these requests?", yes)


def client_limits(
    backend: str,
    concurrency: int,
    rpm: float | None,
    tpm: float | None,
    capabilities: str | None,
) -> ClientLimits:
    """The run's `ClientLimits`, after checking every client option for the backend kind
    `backend` (the preset's `backend.kind`; `capabilities` its `backend.capabilities`)."""
    from vlmsearch.study.concurrency import ClientLimits, backend_options
    from vlmsearch.vlm.base import CAPABILITY_FLAGS, Capabilities, parse_capabilities

    limits = ClientLimits(concurrency, rpm, tpm)
    if capabilities is not None:
        if not capabilities.strip():
            fail("--capabilities needs at least one of " + ", ".join(CAPABILITY_FLAGS))
        parse_capabilities(capabilities, Capabilities())  # an unknown flag: one line, exit 2
    backend_options(backend, capabilities, limits)  # not for the in-process embedded VLM
    return limits
