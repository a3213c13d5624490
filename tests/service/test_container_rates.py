"""The container suite's keyed pass (scripts/containers/test.sh): both API replicas with the
test keys (scripts/containers/test-keys) and a rate of 0.05 requests/s in bursts of 6, on
their one PostgreSQL store. A key's requests through the proxy (which spreads them over both
replicas) and straight to one replica are counted in one bucket: 429 at the same count as one
replica would answer it; another key has its own. Skipped outside that pass."""

from __future__ import annotations

import os

import httpx
import pytest

PROXY = os.environ.get("AUVPLAN_PROXY_URL", "")
DIRECT = os.environ.get("AUVPLAN_BASE_URL", "")
pytestmark = pytest.mark.skipif(
    not (os.environ.get("AUVPLAN_KEYED_PASS") and PROXY and DIRECT),
    reason="needs the keyed pass of the service in containers (make container-test)",
)
KEYS = {"alpha": "alpha-container-test-only-key", "bravo": "bravo-container-test-only-key"}
BURST = 6  # AUVPLAN_RATE_BURST of the pass; its rate (0.05/s) refills one in 20 s


def get(url: str, kid: str | None) -> int:
    headers = {} if kid is None else {"Authorization": f"Bearer {KEYS[kid]}"}
    return httpx.get(url + "/jobs", headers=headers, timeout=30).status_code


def test_a_keys_rate_over_both_replicas_is_its_rate() -> None:
    assert get(PROXY, None) == 401  # keyed: no key, no answer
    codes = [get(DIRECT if i % 3 == 2 else PROXY, "alpha") for i in range(BURST + 2)]
    assert codes == [200] * BURST + [429, 429], codes  # as one replica would count them
    assert get(PROXY, "bravo") == 200  # each key its own bucket
