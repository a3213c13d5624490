"""Zones and charts: the time of examples/harbour.json against case 1, and the frame's accuracy.

    .venv/bin/python bench/zones.py [--repeats N]

Plans each request through ``service.work.planning.run_plan`` in a process of its own (compiled
functions off, one BLAS thread): the first run (its NLPs built) and the median of the repeats
after it, with the status, the starts and the IPOPT iterations, and the ratios harbour / case
1; once with the zones' far pieces screened out of the NLP (the service's way) and once with
every piece in it (the baseline); then the frame's round trip
(lat/lon -> x, y -> lat/lon) and its scale error against geodesic distances (pyproj's Geod)
on a grid over 50 km about the origin. A script, not a test: figures only.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("AUVPLAN_CODEGEN", "off")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
from pyproj import Geod  # noqa: E402

from service.work.planning import run_plan  # noqa: E402
from solvers.model.frame import Frame  # noqa: E402


def _request(name: str, method: str) -> dict[str, Any]:
    body: dict[str, Any] = json.loads((ROOT / "examples" / f"{name}.json").read_text())
    body["method"] = method
    return body


def timed(name: str, method: str, repeats: int) -> dict[str, Any]:
    times, body = [], {}
    for _ in range(repeats + 1):
        t0 = time.perf_counter()
        body = run_plan(_request(name, method))
        times.append(time.perf_counter() - t0)
    s = body["solver"]
    iterations = sum(a.get("iterations") or 0 for a in s.get("starts", []))
    return {
        "request": f"{name} ({method})",
        "status": body["status"],
        "first_s": times[0],
        "median_s": statistics.median(times[1:]) if repeats else times[0],
        "starts": s.get("starts_tried"),
        "ipopt_iterations": iterations,
        "verify_s": s.get("verify_time"),
    }


def frame_accuracy(radius: float = 50_000.0) -> dict[str, float]:
    frame = Frame(59.9, 10.7)
    r = np.linspace(-radius, radius, 81)
    x, y = (a.ravel() for a in np.meshgrid(r, r))
    lat, lon = frame.to_geo(x, y)
    xb, yb = frame.to_local(lat, lon)
    geod = Geod(ellps="WGS84")
    # neighbouring grid points 1 km apart: plane distance against geodesic distance
    i = np.arange(x.size - 1)
    i = i[np.hypot(x[i + 1] - x[i], y[i + 1] - y[i]) < 2_000]
    _, _, d = geod.inv(lon[i], lat[i], lon[i + 1], lat[i + 1])
    plane = np.hypot(x[i + 1] - x[i], y[i + 1] - y[i])
    return {
        "round_trip_max_m": float(np.max(np.hypot(xb - x, yb - y))),
        "scale_error_max_ppm": float(np.max(np.abs(plane / d - 1)) * 1e6),
    }


def child(repeats: int, every_piece: bool) -> None:
    """One process's figures (printed as JSON): case 1, then the harbour."""
    if every_piece:  # the baseline: every convex piece of every zone in the NLP
        import solvers.obstacles.zone as zone

        zone.SCREEN_REACH = 1e9
    rows = [timed("case1", "collocation", repeats), timed("harbour", "collocation", repeats)]
    print(json.dumps(rows))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--every-piece", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.repeats, args.every_piece)
        return
    import subprocess

    for label, extra in (
        ("zone pieces screened", []),
        ("every piece (baseline)", ["--every-piece"]),
    ):
        out = subprocess.run(
            [sys.executable, __file__, "--child", "--repeats", str(args.repeats), *extra],
            check=True, capture_output=True, text=True,
        ).stdout  # fmt: skip
        rows = json.loads(out.strip().splitlines()[-1])
        print(f"-- {label}, a process of its own")
        for row in rows:
            print(
                f"{row['request']:28s} {row['status']:10s} first {row['first_s']:7.3f} s  median "
                f"{row['median_s']:7.3f} s  starts {row['starts']}  IPOPT iterations "
                f"{row['ipopt_iterations']}  verify {row['verify_s']:.3f} s"
            )
        first = rows[1]["first_s"] / rows[0]["first_s"]
        repeat = rows[1]["median_s"] / rows[0]["median_s"]
        print(f"harbour / case 1: first {first:.1f}x, repeat (median) {repeat:.1f}x")
    for key, value in frame_accuracy().items():
        print(f"frame over 50 km: {key} = {value:.3g}")


if __name__ == "__main__":
    main()
