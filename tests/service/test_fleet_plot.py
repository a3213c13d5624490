"""A fleet drawn over real HTTP: POST /plot of a fleet, GET /jobs/{id}/plot of a fleet's job
(PNG and SVG), and the live page planning the fleet example in headless Chromium.

The SVG is read as the picture's structure (service/outputs/fleet_plot.py names its groups):
one path per vehicle in distinct colours, spanning that vehicle's answered trajectory; one
distance curve per pair; the separation a horizontal line; the closest pair marked.
"""

from __future__ import annotations

import itertools
import re
import time
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.problems import assert_problem
from tests.service.test_plot import CHROMIUM, CHROMIUM_ARGS, PNG_MAGIC, _decode_png

SVG = "{http://www.w3.org/2000/svg}"


def two_vehicles(**extra: Any) -> dict[str, Any]:
    """Two vehicles swapping places head-on past a moving obstacle, on a small mesh."""
    body: dict[str, Any] = {
        "vehicles": [
            {"name": "a", "start": {"x": 0, "y": 0}, "goal": {"x": 10, "y": 10}},
            {"name": "b", "start": {"x": 10, "y": 10}, "goal": {"x": 0, "y": 0}},
        ],
        "separation": 3.0,
        "horizon": 10.0,
        "obstacles": [{"name": "ob1", "x": "2.1*t", "y": "11 - 2.1*t", "clearance": 2.0}],
        "options": {"nodes": 24, "samples": 101, "max_wall_time": 120},
    }
    body.update(extra)
    return body


def _vertices(d: str) -> list[tuple[float, float]]:
    nums = [float(v) for v in re.findall(r"-?\d+(?:\.\d+)?(?:e-?\d+)?", d)]
    return list(itertools.pairwise(nums))[::2]


def _group_path(root: ET.Element, gid: str) -> ET.Element:
    group = root.find(f".//{SVG}g[@id='{gid}']")
    assert group is not None, f"no group {gid!r} in the SVG"
    path = group.find(f"{SVG}path")
    assert path is not None, gid
    return path


def _stroke(path: ET.Element) -> str:
    match = re.search(r"stroke:\s*(#[0-9a-fA-F]{6})", path.get("style", ""))
    assert match, path.get("style")
    return match.group(1).lower()


def assert_fleet_svg(svg: bytes, answer: dict[str, Any] | None, names: list[str]) -> None:
    """One path per vehicle in distinct colours, one curve per pair, the separation a
    horizontal line, the closest pair marked; with the answer, each vehicle's path spans its
    trajectory as the answer has it (its ends its first and last samples)."""
    root = ET.fromstring(svg)
    assert root.tag == SVG + "svg"
    ids = {g.get("id") for g in root.iter(SVG + "g")}
    vehicles = sorted(i for i in ids if i and i.startswith("vehicle-"))
    assert vehicles == sorted(f"vehicle-{n}" for n in names)
    colours = [_stroke(_group_path(root, f"vehicle-{n}")) for n in names]
    assert len(set(colours)) == len(names), colours
    pairs = sorted(i for i in ids if i and i.startswith("pair-"))
    assert pairs == sorted(f"pair-{a}-{b}" for a, b in itertools.combinations(names, 2))
    rule = _vertices(_group_path(root, "separation").get("d", ""))
    assert len(rule) == 2 and rule[0][1] == pytest.approx(rule[1][1])  # horizontal
    assert rule[0][0] != pytest.approx(rule[1][0])
    assert "closest" in ids
    for n in names:  # the names are in the legend (matplotlib writes each text as a comment)
        assert f"<!-- {n} -->".encode() in svg
    if answer is None:
        return
    # a vehicle's path in data units: the transform of the panel maps the trajectories' ends
    # to the path's ends, the same affine map for every vehicle
    ends = []
    for v in answer["vehicles"]:
        tr = v["plan"]["trajectory"]
        pts = _vertices(_group_path(root, f"vehicle-{v['name']}").get("d", ""))
        assert 2 <= len(pts) <= len(tr["x"])
        ends.append(((tr["x"][0], tr["x"][-1]), (pts[0][0], pts[-1][0])))
    (xa0, xa1), (pa0, pa1) = ends[0]
    scale = (pa1 - pa0) / (xa1 - xa0)
    for (x0, x1), (p0, p1) in ends:
        assert p1 - p0 == pytest.approx(scale * (x1 - x0), rel=1e-3)


def _job(base_url: str, body: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    resp = httpx.post(base_url + "/jobs", json=body, timeout=30)
    assert resp.status_code == 202, resp.text[:500]
    location = resp.headers["location"]
    deadline = time.monotonic() + 300
    while (job := httpx.get(base_url + location, timeout=30).json())["status"] in (
        "queued",
        "running",
    ):
        assert time.monotonic() < deadline
        time.sleep(0.3)
    assert job["status"] == "done", job
    return location, job["result"]


def test_a_fleet_jobs_plot_draws_every_vehicle_and_pair(base_url: str) -> None:
    location, answer = _job(base_url, two_vehicles())
    assert answer["status"] == "optimal", answer["message"]
    png = httpx.get(base_url + location + "/plot", timeout=120)
    assert png.status_code == 200, png.text[:300]
    assert png.headers["content-type"] == "image/png"
    assert png.content.startswith(PNG_MAGIC)
    width, height = _decode_png(png.content)
    assert width >= 600 and height >= 600
    svg = httpx.get(base_url + location + "/plot", params={"format": "svg"}, timeout=120)
    assert svg.status_code == 200, svg.text[:300]
    assert svg.headers["content-type"].startswith("image/svg+xml")
    assert_fleet_svg(svg.content, answer, ["a", "b"])
    assert b"<!-- ob1 path (a = 2 m) -->" in svg.content  # the shared obstacle as a plan's


def test_post_plot_draws_a_fleet_and_refuses_a_bad_one(base_url: str) -> None:
    three = two_vehicles(separation=2.0)
    three["vehicles"].append({"name": "c", "start": {"x": 10, "y": 0}, "goal": {"x": 0, "y": 10}})
    three["obstacles"] = []
    resp = httpx.post(base_url + "/plot", params={"format": "svg"}, json=three, timeout=300)
    assert resp.status_code == 200, resp.text[:500]
    assert resp.headers["content-disposition"] == 'inline; filename="fleet.svg"'
    assert_fleet_svg(resp.content, None, ["a", "b", "c"])
    # refused before anything is planned, naming which: two starts closer than the separation
    close = two_vehicles()
    close["vehicles"][1]["start"] = {"x": 1, "y": 1}
    problem = assert_problem(httpx.post(base_url + "/plot", json=close, timeout=30), 422)
    assert problem["detail"].startswith("vehicles[1].start"), problem["detail"]


def test_page_draws_a_fleet(base_url: str, tmp_path: Path) -> None:
    """The fleet example on the page: one path per vehicle in its own colour with a legend,
    every pair's distance against the separation, the fleet's figures in the summary."""
    sync_api = pytest.importorskip("playwright.sync_api")
    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} is not installed")
    errors: list[str] = []
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1500, "height": 1000})
            page.on("pageerror", lambda exc: errors.append(str(exc)))
            page.on("console", lambda msg: errors.append(msg.text) if msg.type == "error" else None)
            page.goto(base_url + "/")
            page.wait_for_function(
                "document.querySelector('#example option[value=fleet]') !== null"
            )
            assert "fleet of 4 vehicles" in page.inner_text("#example option[value=fleet]")
            page.select_option("#example", "case1")  # its method is "both": a fleet's is not
            page.click("#load")
            page.wait_for_function("document.querySelector('#scenario').value.includes('2.1*t')")
            page.select_option("#example", "fleet")
            page.click("#load")
            page.wait_for_function("document.querySelector('#scenario').value.includes('v4')")
            assert page.input_value("#method") == "collocation"
            page.fill("#nodes", "20")
            page.click("#plan")
            page.wait_for_function(
                "document.querySelectorAll('#scene path.fleet-path').length === 4",
                timeout=120_000,
            )
            drawn = page.eval_on_selector_all(
                "#scene path.fleet-path",
                "ps => ps.map(p => [p.dataset.vehicle, p.getAttribute('stroke'),"
                " p.getAttribute('d').split('L').length])",
            )
            assert [d[0] for d in drawn] == ["v1", "v2", "v3", "v4"]
            assert len({d[1] for d in drawn}) == 4
            assert all(d[2] > 100 for d in drawn)  # the answers' samples (241 a vehicle)
            legend = page.eval_on_selector("#scene g.legend", "g => g.textContent")
            assert all(name in legend for name in ("v1", "v2", "v3", "v4"))
            # the distance chart: six pairs, the separation line flat at 3 m, the closest marked
            assert page.eval_on_selector_all("#inputs polyline.pair-distance", "p => p.length") == 6
            y1, y2 = (page.get_attribute("#separation-line", a) for a in ("y1", "y2"))
            assert y1 is not None and y1 == y2
            # the closest pair's least distance (3.03 m, just over the separation) on the line
            cy = page.get_attribute("#closest-mark", "cy")
            assert cy is not None and abs(float(cy) - float(y1)) < 3
            summary = page.inner_text("#summary")
            assert "optimal" in summary
            assert "scheme joint" in summary or "scheme prioritized" in summary
            assert "total energy" in summary and "closest" in summary
            page.eval_on_selector(
                "#slider",
                "s => { s.value = '500'; s.dispatchEvent(new Event('input', {bubbles: true})); }",
            )
            assert page.inner_text("#clock") == "t = 6.00 s"
            assert "v1-v2" in page.inner_text("#readout")
            page.screenshot(path=str(tmp_path / "fleet.png"), full_page=True)
        finally:
            browser.close()
    assert not errors, errors
