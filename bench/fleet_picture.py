"""The guide's picture of a fleet: examples/fleet.json planned, drawn from the answer alone.

    .venv/bin/python bench/fleet_picture.py [--out docs/img/fleet-swap.png]

Plans the four-vehicle swap across a square in this process (the service's own fleet path:
schema, admission, prioritized planning, the answer) and draws it as ``/plot`` does
(:func:`service.outputs.fleet_plot.render_fleet`): every vehicle's path in its own colour
among the shared obstacles, and every pair's distance over time against the separation.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("AUVPLAN_CODEGEN", "off")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from schemas.fleet import FleetRequest  # noqa: E402
from service.config import Settings  # noqa: E402
from service.inputs.fleet import fleet_job  # noqa: E402
from service.outputs.fleet_plot import render_fleet  # noqa: E402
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
    fmt = "svg" if args.out.suffix == ".svg" else "png"
    args.out.write_bytes(render_fleet(request, answer, fmt))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
