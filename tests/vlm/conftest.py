"""Shared fixtures of the VLM tests."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest

from vlmsearch.vlm.serve.server import FaultHook, ServerThread, create_app

#: The model name `serve`'s servers answer to (the test modules' MODEL).
SERVED_MODEL = "vlmsearch-test"


@pytest.fixture
def serve() -> Iterator[Callable[..., ServerThread]]:
    """`serve(fault=None)` starts a `vlmsearch vlm serve` app on 127.0.0.1 (the embedded
    VLM and parsers, model `SERVED_MODEL`); every server started is stopped afterwards.
    A module with a server of its own (another backend) defines its own `serve`."""
    started: list[ServerThread] = []

    def start(fault: FaultHook | None = None) -> ServerThread:
        srv = ServerThread(create_app(model_name=SERVED_MODEL, fault=fault)).start()
        started.append(srv)
        return srv

    yield start
    for srv in started:
        srv.stop()
