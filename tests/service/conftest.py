"""Fixtures of the service's tests: a PostgreSQL cluster for the shared store (skipped, with
the reason, where the server is not installed)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from tests.postgres import Postgres, binaries


@pytest.fixture(scope="session")
def postgres() -> Iterator[Postgres]:
    """One cluster for the session; each test takes a database of its own from it."""
    bindir = binaries()
    if bindir is None:
        pytest.skip("PostgreSQL server binaries (initdb, pg_ctl) are not installed")
    cluster = Postgres(bindir).start()
    try:
        yield cluster
    finally:
        cluster.destroy()


@pytest.fixture
def pg_url(postgres: Postgres) -> Iterator[str]:
    """An empty database of the session's cluster (the cluster restarted if a test stopped it)."""
    if not postgres.running():
        postgres.start()
    yield postgres.new_database()
