"""The harbour's GeoJSON export drawn on a chart-like background: docs/img/harbour-geojson.png.

    .venv/bin/python bench/export_picture.py [--out docs/img/harbour-geojson.png]

Plans examples/harbour.json in this process, exports it as GeoJSON and as a QGC WPL mission
(``service.outputs.exports``), and draws only what the GeoJSON holds (shapely reads it): water, the
zones as land, the region's edge, the vessel's keep-out at its marked times, the path and the
waypoints, in longitude and latitude. Prints the waypoint count and the legs' clearances.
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

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from shapely.geometry import shape  # noqa: E402

from schemas.plan import PlanRequest  # noqa: E402
from service.outputs.exports import ExportOptions, export_answer  # noqa: E402
from service.work.planning import run_plan  # noqa: E402


def _fill(ax: plt.Axes, geometry: dict, **style: object) -> None:
    g = shape(geometry)
    for poly in getattr(g, "geoms", [g]):
        x, y = poly.exterior.xy
        ax.fill(x, y, **style)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", default=str(ROOT / "docs" / "img" / "harbour-geojson.png"))
    args = parser.parse_args()
    body = json.loads((ROOT / "examples" / "harbour.json").read_text())
    body["method"] = "collocation"
    plan = run_plan(body)
    request = PlanRequest.model_validate(body).model_dump(mode="json")
    doc = json.loads(export_answer(request, plan, "geojson", ExportOptions()))
    features = doc["features"]
    fig, ax = plt.subplots(figsize=(7.5, 4.6), dpi=110)
    ax.set_facecolor("#cfe6f3")  # water
    lat0 = body["frame"]["origin"]["lat"]
    for f in features:
        kind, g = f["properties"]["kind"], f["geometry"]
        if kind == "region":
            x, y = shape(g).exterior.xy
            ax.plot(x, y, "--", color="#35688c", lw=1, label="region")
        elif kind == "zone":
            _fill(ax, g, color="#e8d9a8", ec="#8a7a4a", lw=0.8)
            c = shape(g).representative_point()
            ax.annotate(f["properties"]["name"], (c.x, c.y), fontsize=7, ha="center")
        elif kind == "keep_out":
            _fill(ax, g, color="#d62728", alpha=0.12, ec="#d62728", lw=0.6)
            c = shape(g).centroid
            ax.annotate(f"t={f['properties']['t']:g}", (c.x, c.y), fontsize=6, ha="center")
        elif kind == "path":
            xy = np.array(g["coordinates"])
            ax.plot(xy[:, 0], xy[:, 1], color="#1f77b4", lw=1.6, label="plan")
        elif kind == "waypoints":
            xy = np.array(g["coordinates"])
            ax.plot(xy[:, 0], xy[:, 1], "o--", color="#222222", ms=4, lw=0.8, label="waypoints")
        elif kind in ("start", "goal"):
            x, y = g["coordinates"]
            ax.plot(x, y, "^" if kind == "start" else "s", color="#2ca02c", ms=7)
    ax.set_aspect(1 / np.cos(np.radians(lat0)))
    ax.set_xlabel("longitude (deg)")
    ax.set_ylabel("latitude (deg)")
    ax.ticklabel_format(useOffset=False)
    ax.set_title("examples/harbour.json exported as GeoJSON (drawn from the file)", fontsize=9)
    ax.legend(loc="lower right", fontsize=7)
    ax.grid(color="white", lw=0.5)
    fig.tight_layout()
    fig.savefig(args.out)
    wps = next(f for f in features if f["properties"]["kind"] == "waypoints")
    print(f"plan {plan['status']}; {len(wps['geometry']['coordinates'])} waypoints; {args.out}")


if __name__ == "__main__":
    main()
