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
    from vlmsearch.study.concurrency import ClientLimits

__all__ = [
    "CAPABILITIES_OPTION",
    "CONCURRENCY_OPTION",
    "RPM_OPTION",
    "TPM_OPTION",
    "client_limits",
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
