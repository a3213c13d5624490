"""The closed loop of bench/closed_loop.py as a test, through the suite's real server: a
simulated vehicle (model mismatch, a current) follows the latest plan of a WS /replan session
while the truth obstacle turns half-way, reported by noisy tracks. Checked independently of
the service: the true distance every 0.01 s never below the clearance, the vehicle at the
goal at T; the energy against the offline optimum is reported, not judged (timing-free)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[2] / "bench"


def test_the_closed_loop_keeps_the_true_clearance_and_arrives(base_url: str) -> None:
    sys.path.insert(0, str(BENCH))
    try:
        import closed_loop
    finally:
        sys.path.remove(str(BENCH))
    res = closed_loop.run(base_url, seed=1)
    assert res["min_true_distance"] >= closed_loop.CLEARANCE, res
    assert res["final_position_error"] <= 0.1, res
    assert sum(res["statuses"].values()) >= 90, res  # an answer to every update
    assert not any(s.startswith("error") for s in res["statuses"]), res
    assert res["offline_optimum"] is not None and math.isfinite(res["energy_ratio"]), res
    print(res)
