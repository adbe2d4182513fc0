"""The six elicitation interfaces: prompt, JSON schema and parser to a categorical q (DESIGN §5).

Each interface turns one image and the attributes asked (`AttributeQuery`, the value
set V_a of each) into chat requests, and the backend's answers into one categorical
distribution per attribute, in V_a's order (paper eq. 6 for Direct-Score). Answers
that cannot be parsed raise one `MalformedAnswerError` subclass carrying the raw
text. Each interface is one class (`ElicitationInterface`, in `base`) owning its prompt,
schema and parser only (how the embedded VLM answers it is the embedded model's business:
`vlmsearch.vlm.embedded.register_answer_writer`); the classes are registered by name in
`INTERFACES` (a `vlmsearch.registry.Registry`; plugins add to it through the entry-point
group ``vlmsearch.interfaces``) and `get_interface(name)` builds one. Modules: `base` (the
class, the registry), `parsing` (shared JSON parsing), one module per family: `direct`,
`token_logprob`, `sampling`, `verbal`.

Parsing conventions shared by every JSON interface:

* finish_reason "length" raises `TruncatedError`; "refusal"/"content_filter", an
  empty answer, a JSON object with a "refusal" key or a text that opens like a
  refusal ("I'm sorry", "I can't", ...) raise `RefusalError`;
* a Markdown code fence around the JSON is removed, and prose around a single
  JSON object is tolerated (the outermost {...} is parsed); JSON that stops
  mid-way raises `TruncatedError`, any other non-JSON text `NotJSONError`;
* value names match V_a case-insensitively, after trimming spaces; top-level keys
  for attributes that were not asked are ignored;
* numbers must be JSON numbers (not strings or booleans) and finite.
"""

from __future__ import annotations

from typing import Any

from vlmsearch.errors import ConfigError
from vlmsearch.registry import parse_spec
from vlmsearch.vlm.errors import UnknownInterfaceError

# the family modules register their classes on import, in the paper's order (the classes'
# one home is `vlmsearch.vlm`)
from vlmsearch.vlm.interfaces import direct, sampling, token_logprob, verbal  # noqa: F401
from vlmsearch.vlm.interfaces.base import (
    FULL_CAPABILITIES,
    INTERFACES,
    SYSTEM_PROMPT,
    ElicitationInterface,
)
from vlmsearch.vlm.interfaces.parsing import load_json_answer
from vlmsearch.vlm.interfaces.token_logprob import option_labels

__all__ = [
    "FULL_CAPABILITIES",
    "PAPER_INTERFACES",
    "SYSTEM_PROMPT",
    "load_json_answer",
    "option_labels",
]

#: The six interfaces of DESIGN §5 in its order, the order studies and tables list them in.
PAPER_INTERFACES: tuple[str, ...] = (
    "direct-score",
    "direct-probability",
    "token-logprob",
    "sampling",
    "verbal-top1",
    "verbal-topk",
)


def interface_names() -> tuple[str, ...]:
    """Every registered interface: the paper's six in its order, then any others by name."""
    names = INTERFACES.names()
    return tuple(n for n in PAPER_INTERFACES if n in names) + tuple(
        n for n in names if n not in PAPER_INTERFACES
    )


def get_interface(name: str | ElicitationInterface, **params: Any) -> ElicitationInterface:
    """The interface registered as `name`, built with `params` (such as n, temperature, k).

    `name` may also be a spec ``name:key=value:...`` (``sampling:n=5``); an instance is
    returned as it is. Unknown names raise `UnknownInterfaceError`, unknown or ill-typed
    parameters `ConfigError`.
    """
    if isinstance(name, ElicitationInterface):
        if params:
            raise ConfigError("parameters go to get_interface with a name, not an instance")
        return name
    if not isinstance(name, str) or name.split(":", 1)[0].strip().lower() not in INTERFACES:
        raise UnknownInterfaceError(
            f"unknown interface {name!r}; known: {', '.join(interface_names())}"
        )
    spec = parse_spec(name)
    if spec.params and params:
        raise ConfigError("give interface parameters in the spec or as keywords, not both")
    try:
        return INTERFACES.make(spec.name, **(spec.params or params))
    except TypeError as exc:
        raise ConfigError(f"bad parameters for interface {name!r}: {exc}") from None
