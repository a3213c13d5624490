"""Uploaded forecasts on the shared store, over real HTTP: two replicas (servers of their own
data directories on one throw-away PostgreSQL cluster, skipped where it is not installed). A
dataset uploaded through one is listed, described and planned in through the other, belongs
to its key there too, and once deleted through either is gone from both."""

from __future__ import annotations

from pathlib import Path

import httpx
import numpy as np

from tests.forecasts import projected, uniform, write
from tests.service.test_access import auth, keyed_server
from tests.service.test_forecasts_http import NETCDF, SAME_ENERGY_RTOL, closed_body


def test_a_dataset_is_every_replicas(tmp_path: Path, pg_url: str) -> None:
    for name in ("one", "two"):
        (tmp_path / name).mkdir()
    one = keyed_server(tmp_path / "one", AUVPLAN_DATABASE_URL=pg_url, AUVPLAN_WORKERS="1")
    two = keyed_server(tmp_path / "two", AUVPLAN_DATABASE_URL=pg_url, AUVPLAN_WORKERS="1")
    try:
        a, b = one.start().url, two.start().url
        north, east = np.linspace(-100, 200, 16), np.linspace(-150, 150, 13)
        body = write(projected(uniform(0.15, -0.2), north, east), tmp_path / "u.nc")
        created = httpx.post(a + "/currents", content=body, headers={**NETCDF, **auth("alpha")},
                             timeout=60)  # fmt: skip
        assert created.status_code == 201, created.text
        dataset = created.json()["id"]
        seen = httpx.get(f"{b}/currents/{dataset}", headers=auth("alpha"), timeout=30)
        assert seen.status_code == 200 and seen.json()["summary"] == created.json()["summary"]
        listed = httpx.get(f"{b}/currents", headers=auth("alpha"), timeout=30).json()
        assert dataset in str(listed)
        other = httpx.get(f"{b}/currents/{dataset}", headers=auth("bravo"), timeout=30)
        assert other.status_code == 404  # another key's dataset does not exist, there too
        planned = httpx.post(b + "/plan", json=closed_body({"dataset": dataset}),
                             headers=auth("alpha"), timeout=300)  # fmt: skip
        by_numbers = httpx.post(b + "/plan", json=closed_body({"x": 0.15, "y": -0.2}),
                                headers=auth("alpha"), timeout=300)  # fmt: skip
        p, q = planned.json(), by_numbers.json()
        assert p["status"] == q["status"] == "optimal", (p.get("message"), q.get("message"))
        ep, eq = p["energy"]["objective"], q["energy"]["objective"]
        assert abs(ep - eq) <= SAME_ENERGY_RTOL * eq
        gone = httpx.delete(f"{b}/currents/{dataset}", headers=auth("alpha"), timeout=30)
        assert gone.status_code in (200, 204), gone.text
        for url in (a, b):
            assert httpx.get(f"{url}/currents/{dataset}", headers=auth("alpha"),
                             timeout=30).status_code == 404  # fmt: skip
            late = httpx.post(url + "/plan", json=closed_body({"dataset": dataset}),
                              headers=auth("alpha"), timeout=60)  # fmt: skip
            assert late.status_code == 422, late.text
    finally:
        one.stop()
        two.stop()
