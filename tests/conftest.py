"""Test fixtures: a real uvicorn server, or the one at AUVPLAN_BASE_URL (e.g. a container)."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest
from hypothesis import settings

from tests.servers import ROOT, Server

# CI runs the property tests derandomized (a fixed example sequence, the same on every run);
# locally each run explores new examples.
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")

# The suite runs the indirect method's functions on CasADi's VM (its servers inherit this):
# a background compile of 30-55 s per structure would load the machine under timing-sensitive
# tests. tests/solvers/test_codegen.py turns code generation on for itself, in its own cache.
os.environ.setdefault("AUVPLAN_CODEGEN", "off")

__all__ = ["ROOT"]


@pytest.fixture(scope="session")
def local_server() -> bool:
    """True when the suite starts its own server (so its settings are known)."""
    return not os.environ.get("AUVPLAN_BASE_URL")


@pytest.fixture(scope="session")
def base_url(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    external = os.environ.get("AUVPLAN_BASE_URL")
    if external:
        yield external.rstrip("/")
        return
    root = tmp_path_factory.mktemp("server")
    server = Server(
        root / "data", root / "uvicorn.log", AUVPLAN_WORKERS="1", AUVPLAN_QUEUE_SIZE="1"
    )
    server.env.pop("AUVPLAN_WARM_UP")  # the default: warm the worker up, as in production
    try:
        yield server.start().url
    finally:
        server.stop()
