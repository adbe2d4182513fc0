"""The typed error the belief layer raises for bad observations or bad maths inputs.

Constructor parameters that are configuration (grid shape, p_d, N, a constant
reliability weight) raise `vlmsearch.errors.ConfigError` instead.
"""

from __future__ import annotations

from vlmsearch.errors import VlmsearchError

__all__: list[str] = []


class BeliefError(VlmsearchError, ValueError):
    """An observation or array handed to a belief is malformed or inconsistent with it."""
