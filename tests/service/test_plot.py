"""Pictures and the live page over real HTTP: POST /plot, GET /, /examples, POST /obstacles."""

from __future__ import annotations

import io
import json
import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.problems import EXAMPLES, assert_problem, example

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


def _quick_case1() -> dict[str, Any]:
    body = example("case1")
    body["method"] = "collocation"
    body["options"]["nodes"] = 40
    return body


def _decode_png(data: bytes) -> tuple[int, int]:
    """(width, height) of a PNG, decoded by PIL or matplotlib."""
    try:
        from PIL import Image

        with Image.open(io.BytesIO(data)) as img:
            img.load()
            return img.size
    except ImportError:
        import matplotlib.image

        pixels = matplotlib.image.imread(io.BytesIO(data), format="png")
        return int(pixels.shape[1]), int(pixels.shape[0])


def test_plot_png_and_tracking(base_url: str) -> None:
    body = _quick_case1()
    body["tracking"] = {}  # adds the third panel
    resp = httpx.post(base_url + "/plot", json=body, timeout=120)
    assert resp.status_code == 200, resp.text
    assert resp.headers["content-type"] == "image/png"
    assert resp.content.startswith(PNG_MAGIC)
    width, height = _decode_png(resp.content)
    assert width >= 600 and height >= 600


def test_plot_svg(base_url: str) -> None:
    resp = httpx.post(
        base_url + "/plot", params={"format": "svg"}, json=_quick_case1(), timeout=120
    )
    assert resp.status_code == 200, resp.text
    assert resp.headers["content-type"].startswith("image/svg+xml")
    root = ET.fromstring(resp.content)
    assert root.tag.endswith("svg")
    assert b"<svg" in resp.content


def test_plot_bad_format_and_unplannable(base_url: str) -> None:
    resp = httpx.post(base_url + "/plot", params={"format": "gif"}, json=_quick_case1(), timeout=30)
    problem = assert_problem(resp, 422)
    assert "format" in problem["detail"]
    assert problem["errors"][0]["loc"] == "query.format"
    # case 3 as the paper states it: the goal is inside ob3's keep-out at t = T
    resp = httpx.post(base_url + "/plot", json=example("case3"), timeout=30)
    problem = assert_problem(resp, 422)
    assert "ob3" in problem["detail"] and "goal" in problem["detail"]


def test_index_page_and_assets(base_url: str) -> None:
    resp = httpx.get(base_url + "/", timeout=10)
    assert resp.status_code == 200
    assert resp.headers["content-type"].startswith("text/html")
    page = resp.text
    assert "/static/app.js" in page and "/static/style.css" in page
    assert "/static/fleet.js" in page
    assert "cdn" not in page.lower()
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", page)
    assets = (("app.js", "javascript"), ("fleet.js", "javascript"), ("style.css", "text/css"))
    for asset, kind in assets:
        got = httpx.get(f"{base_url}/static/{asset}", timeout=10)
        assert got.status_code == 200 and kind in got.headers["content-type"]
        assert "cdn" not in got.text.lower() and "https://" not in got.text
    assert httpx.get(base_url + "/static/nope.js", timeout=10).status_code == 404


def test_examples(base_url: str) -> None:
    listing = httpx.get(base_url + "/examples", timeout=10).json()["examples"]
    names = [e["name"] for e in listing]
    assert "case1" in names and names == sorted(names)
    assert all(e["summary"] for e in listing)
    got = httpx.get(base_url + "/examples/case1", timeout=10)
    assert got.status_code == 200
    assert got.json() == json.loads((EXAMPLES / "case1.json").read_text())
    for bad in ("nope", "..%2Fpyproject", "case1.json"):
        assert_problem(httpx.get(f"{base_url}/examples/{bad}", timeout=10), 404)


def test_obstacles_match_closed_form(base_url: str) -> None:
    times = [i * 0.01 for i in range(1001)]
    body = {
        "obstacles": [
            {"name": "line", "x": "2.1*t", "y": "11 - 2.1*t", "clearance": 4},
            {"x": "8 + 2*cos(60*t)", "y": "8 + 2*sin(60*t)"},
            {"x": 6, "y": 8.5},
        ],
        "times": times,
    }
    resp = httpx.post(base_url + "/obstacles", json=body, timeout=30)
    assert resp.status_code == 200, resp.text
    out = resp.json()
    assert out["t"] == times
    line, circle, static = out["obstacles"]
    assert (line["name"], line["clearance"]) == ("line", 4)
    assert (circle["name"], circle["clearance"]) == ("ob2", None)
    for i, t in enumerate(times):
        assert line["x"][i] == pytest.approx(2.1 * t, abs=1e-12)
        assert line["y"][i] == pytest.approx(11 - 2.1 * t, abs=1e-12)
        assert circle["x"][i] == pytest.approx(8 + 2 * math.cos(60 * t), abs=1e-12)
        assert circle["y"][i] == pytest.approx(8 + 2 * math.sin(60 * t), abs=1e-12)
    assert set(static["x"]) == {6.0} and set(static["y"]) == {8.5}


@pytest.mark.parametrize(
    ("body", "where"),
    [
        ({"obstacles": [{"x": "t", "y": 0}] * 17, "times": [0]}, "obstacles"),
        ({"obstacles": [{"x": "t", "y": 0}], "times": [0.0] * 20002}, "times"),
        ({"obstacles": [{"x": "t", "y": 0}], "times": []}, "times"),
        ({"obstacles": [{"x": "__import__('os')", "y": 0}], "times": [0]}, "obstacles[0].x"),
        ({"obstacles": [{"x": "t", "y": "log(t - 1)"}], "times": [0, 2]}, "obstacles[0].y"),
        ({"obstacles": [{"x": "t", "y": 0, "z": 1}], "times": [0]}, "obstacles[0].z"),
    ],
)
def test_obstacles_bounded_and_validated(base_url: str, body: dict[str, Any], where: str) -> None:
    problem = assert_problem(httpx.post(base_url + "/obstacles", json=body, timeout=30), 422)
    assert problem["detail"].startswith(where), problem["detail"]


def test_obstacles_rejects_non_finite_time(base_url: str) -> None:
    raw = b'{"obstacles": [{"x": "t", "y": 0}], "times": [0, NaN]}'
    resp = httpx.post(
        base_url + "/obstacles",
        content=raw,
        headers={"content-type": "application/json"},
        timeout=30,
    )
    assert_problem(resp, 422)


def test_page_in_browser(base_url: str, tmp_path: Path) -> None:
    """Load case 1, plan it, see the path drawn, scrub the time slider, take a screenshot."""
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
                "document.querySelector('#example option[value=case1]') !== null"
            )
            page.select_option("#example", "case1")
            page.click("#load")
            page.wait_for_function("document.querySelector('#scenario').value.includes('2.1*t')")
            page.select_option("#method", "collocation")
            page.fill("#nodes", "40")
            page.click("#plan")
            page.wait_for_function(
                "(() => { const p = document.querySelector('#vehicle-path');"
                " return p !== null && p.getAttribute('d').split('L').length > 100; })()",
                timeout=60_000,
            )
            assert "optimal" in page.inner_text("#summary")
            assert "ob1" in page.inner_text("#summary")
            before = page.get_attribute("#vehicle-now", "transform")
            page.eval_on_selector(
                "#slider",
                "s => { s.value = '500'; s.dispatchEvent(new Event('input', {bubbles: true})); }",
            )
            assert page.inner_text("#clock") == "t = 5.00 s"
            assert page.get_attribute("#vehicle-now", "transform") != before
            assert "ob1" in page.inner_text("#readout")
            shot = tmp_path / "page.png"
            page.screenshot(path=str(shot), full_page=True)
            seen = list(errors)
            # a request that fails leaves no plan on screen, still marked optimal
            page.fill("#nodes", "3")
            page.click("#plan")
            page.wait_for_function("document.querySelector('#error').innerText.includes('422')")
            assert "optimal" not in page.inner_text("#summary")
            assert page.query_selector("#vehicle-path") is None
            assert page.is_disabled("#play")
        finally:
            browser.close()
    data = shot.read_bytes()
    assert data.startswith(PNG_MAGIC) and len(data) > 10_000
    assert not seen, seen


def test_docs_page_try_it_out_answers_200(base_url: str) -> None:
    """The docs page's "Try it out" of POST /plan, executed as it is filled, answers 200."""
    sync_api = pytest.importorskip("playwright.sync_api")
    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} is not installed")
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            page.goto(base_url + "/docs")
            op = page.locator("#operations-plan-plan_plan_post")
            op.locator(".opblock-summary").first.click()
            op.locator(".try-out__btn").click()
            body = op.locator("textarea.body-param__text").input_value()
            assert '"2.1*t"' in body  # the paper's case 1, not placeholders
            op.locator(".execute").click()
            status = op.locator(".live-responses-table tr.response .response-col_status").first
            status.wait_for(timeout=120_000)
            assert status.inner_text().strip().startswith("200"), status.inner_text()
        finally:
            browser.close()


def test_zones_endpoint_maps_the_chart_into_the_plane(base_url: str) -> None:
    """POST /zones (for the page): the harbour's zones and region as rings in the plan's NED
    plane, the same positions pyproj gives for their [lon, lat]."""
    from solvers.model.frame import Frame

    req = example("harbour")
    body = {"frame": req["frame"], "zones": req["zones"], "region": req["region"]}
    resp = httpx.post(base_url + "/zones", json=body, timeout=30)
    assert resp.status_code == 200, resp.text[:300]
    zones = resp.json()["zones"]
    assert [z["name"] for z in zones] == ["breakwater", "pier", "island", "region"]
    assert zones[-1]["kind"] == "region" and zones[0]["kind"] == "zone"
    o = req["frame"]["origin"]
    lon, lat = req["zones"][1]["geometry"]["coordinates"][0][0]
    x, y = Frame(o["lat"], o["lon"]).to_local([lat], [lon])
    pier = zones[1]["rings"][0]
    assert (
        min(abs(px - x[0]) + abs(py - y[0]) for px, py in zip(pier["x"], pier["y"], strict=True))
        < 1e-6
    )
    bad = {
        "zones": [
            {
                "geometry": {
                    "type": "Polygon",
                    "coordinates": [[[0, 0], [1, 1], [1, 0], [0, 1], [0, 0]]],
                },
                "clearance": 1,
            }
        ]
    }
    problem = assert_problem(httpx.post(base_url + "/zones", json=bad, timeout=30), 422)
    assert "zones[0].geometry" in problem["detail"]


def test_page_draws_the_harbour_zones(base_url: str, tmp_path: Path) -> None:
    """The harbour on the page: its zones and region drawn, the plan optimal, the origin
    listed, no script errors."""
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
                "document.querySelector('#example option[value=harbour]') !== null"
            )
            page.select_option("#example", "harbour")
            page.click("#load")
            page.wait_for_function(
                "document.querySelector('#scenario').value.includes('breakwater')"
            )
            page.select_option("#method", "collocation")
            page.click("#plan")
            page.wait_for_function(
                "document.querySelectorAll('#scene path.zone').length === 3", timeout=120_000
            )
            assert page.query_selector("#scene path.region") is not None
            assert "optimal" in page.inner_text("#summary")
            assert "chart origin 59.9075" in page.inner_text("#summary")
            page.screenshot(path=str(tmp_path / "harbour.png"), full_page=True)
        finally:
            browser.close()
    assert not errors, errors
