"""The guide's picture of a fleet: examples/fleet.json planned, drawn from the answer alone.

    .venv/bin/python bench/fleet_picture.py [--out docs/img/fleet-swap.png]

Plans the four-vehicle swap across a square in this process (the service's own fleet path:
schema, admission, prioritized planning, the answer) and draws what the answer holds: every
vehicle's path in its own colour with its separation disk at a few times, and every pair's
distance over time (from the answer's samples) against the separation.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("AUVPLAN_CODEGEN", "off")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from schemas.fleet import FleetRequest  # noqa: E402
from service.config import Settings  # noqa: E402
from service.inputs.fleet import fleet_job  # noqa: E402
from service.work.fleet import fleet_body  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "img" / "fleet-swap.png")
    args = parser.parse_args()
    request = json.loads((ROOT / "examples" / "fleet.json").read_text())
    answer = fleet_body(
        fleet_job(FleetRequest.model_validate(request), Settings(warm_up=False), None)
    )
    print(answer["status"], answer["message"])
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.8))
    half = 0.5 * request["separation"]
    paths = {}
    for k, v in enumerate(answer["vehicles"]):
        tr = v["plan"]["trajectory"]
        t, x, y = (np.asarray(tr[key]) for key in ("t", "x", "y"))
        paths[v["name"]] = (t, x, y)
        colour = f"C{k}"
        left.plot(y, x, color=colour, label=v["name"])
        for i in np.linspace(0, t.size - 1, 5).astype(int):
            left.add_patch(plt.Circle((y[i], x[i]), half, color=colour, alpha=0.15))
            left.annotate(f"{t[i]:.0f}", (y[i], x[i]), fontsize=7, color=colour)
    left.set_aspect("equal")
    left.set_xlabel("y east (m)")
    left.set_ylabel("x north (m)")
    left.set_title("paths; disks of half the separation at 0, T/4, ... T (s)")
    left.legend(fontsize=8)
    for a, b in itertools.combinations(paths, 2):
        t, xa, ya = paths[a]
        _, xb, yb = paths[b]
        right.plot(t, np.hypot(xa - xb, ya - yb), label=f"{a}-{b}")
    right.axhline(request["separation"], color="k", linestyle="--", label="separation")
    right.set_xlabel("t (s)")
    right.set_ylabel("distance (m)")
    closest = answer["closest"]
    right.set_title(
        f"pairs: closest {closest['vehicles'][0]}-{closest['vehicles'][1]} "
        f"{closest['min_distance']:.4f} m at {closest['at_time']:.2f} s (proven)"
    )
    right.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
