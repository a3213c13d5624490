"""A water current over real HTTP beyond the plan itself: tracking in the request's current
(and a mismatch), /plot's arrows, the live page's POST /current, and /jobs."""

from __future__ import annotations

import json
import math
import time
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from tests.problems import assert_problem, example

#: A field in x, y and t (m/s), about 0.3 m/s over case 1's square.
FIELD = {"x": "0.25 + 0.01*y", "y": "0.1*sin(0.5*t) - 0.005*x"}
OPPOSITE = {"x": "-(0.25 + 0.01*y)", "y": "-(0.1*sin(0.5*t) - 0.005*x)"}
SVG = "{http://www.w3.org/2000/svg}"
CHROMIUM = Path("/usr/bin/chromium")


def quick(current: dict[str, Any] | None = FIELD, nodes: int = 40) -> dict[str, Any]:
    body = example("case1")
    body["method"] = "collocation"
    body["options"]["nodes"] = nodes
    if current is not None:
        body["current"] = dict(current)
    return body


def plan(base_url: str, body: dict[str, Any]) -> dict[str, Any]:
    resp = httpx.post(base_url + "/plan", json=body, timeout=120)
    assert resp.status_code == 200, resp.text
    out: dict[str, Any] = resp.json()
    assert out["status"] == "optimal", out["message"]
    return out


# ---------------------------------------------------------------------------------- tracking
def test_tracking_is_in_the_requests_current_unless_told_otherwise(base_url: str) -> None:
    still = quick(None)
    still["tracking"] = {}
    in_still = plan(base_url, still)["tracking"]
    body = quick()
    body["tracking"] = {}
    same = plan(base_url, body)
    tr = same["tracking"]
    # the plant meets the planned current and the controller expects it: as close as still
    # water's tracking of a still-water plan (both measured 0.40 mm rms, 1.7 mm max)
    assert tr["rms_position_error"] < 2 * in_still["rms_position_error"] + 1e-4
    assert tr["max_position_error"] < 2 * in_still["max_position_error"] + 1e-4
    assert tr["energy_spent"] == pytest.approx(same["energy"]["objective"], rel=0.02)
    # the start state is over ground, as the plan's
    assert (tr["x"][0], tr["y"][0], tr["u"][0], tr["v"][0]) == (0, 0, 0, 0)
    # tracking.current overrides the plant's water: a mismatch shows as tracking error
    body["tracking"] = {"current": OPPOSITE}
    mismatch = plan(base_url, body)["tracking"]
    assert mismatch["max_position_error"] > 20 * tr["max_position_error"]  # measured 11 cm
    assert mismatch["energy_spent"] > 1.5 * tr["energy_spent"]


def test_a_plant_current_too_fast_on_the_region_is_422(base_url: str) -> None:
    body = quick()
    body["tracking"] = {"current": {"x": 0, "y": "3*x"}}  # 30 m/s at the goal's x = 10 m
    problem = assert_problem(httpx.post(base_url + "/plan", json=body, timeout=30), 422)
    assert problem["errors"][0]["loc"] == "tracking.current.y", problem
    body["tracking"] = {"current": {"x": "t" + " " * 500}}
    problem = assert_problem(httpx.post(base_url + "/plan", json=body, timeout=30), 422)
    assert "tracking.current" in problem["detail"]


def test_track_a_reference_planned_in_a_current(base_url: str) -> None:
    """POST /track with the current the reference was planned in: the controller expects it
    and the vehicle meets it, so the plan is tracked as closely as in still water and costs
    the plan's energy; without it (the controller and the vehicle in still water) the path
    costs more; a mismatch by tracking.current shows as error; bad fields are 422s."""
    planned = plan(base_url, quick())
    ref = {k: planned["trajectory"][k] for k in ("t", "x", "y", "psi")}

    def tracked(extra: dict[str, Any]) -> dict[str, Any]:
        body = {"reference": ref, "limits": {"X": 700}, "tracking": {"dt": 0.014}, **extra}
        resp = httpx.post(base_url + "/track", json=body, timeout=60)
        assert resp.status_code == 200, resp.text
        out: dict[str, Any] = resp.json()
        return out

    same = tracked({"current": FIELD})
    assert same["rms_position_error"] < 0.01
    assert same["energy_spent"] == pytest.approx(planned["energy"]["objective"], rel=0.02)
    # in still water the same path costs more (measured 1.24e6 against 8.36e5): the current
    # carried the vehicle part of the way
    still = tracked({})
    assert still["energy_spent"] > 1.2 * same["energy_spent"]
    mismatch = tracked({"current": FIELD, "tracking": {"dt": 0.014, "current": OPPOSITE}})
    assert mismatch["rms_position_error"] > 10 * same["rms_position_error"]
    for where, extra in (
        ("current.x", {"current": {"x": "1/x", "y": 0}}),
        ("tracking.current.y", {"tracking": {"current": {"x": 0, "y": "50*sin(t)"}}}),
    ):
        body = {"reference": ref, **extra}
        problem = assert_problem(httpx.post(base_url + "/track", json=body, timeout=60), 422)
        assert where in problem["detail"], problem["detail"]


# ---------------------------------------------------------------------------------- /plot
def _arrows(svg: bytes) -> list[ET.Element]:
    """The paths of the SVG's group with id "current" (matplotlib writes one per arrow)."""
    root = ET.fromstring(svg)
    groups = [g for g in root.iter(SVG + "g") if g.get("id") == "current"]
    assert len(groups) <= 1
    return [] if not groups else list(groups[0].iter(SVG + "path"))


def test_plot_draws_the_current_as_arrows(base_url: str) -> None:
    resp = httpx.post(base_url + "/plot", params={"format": "svg"}, json=quick(), timeout=120)
    assert resp.status_code == 200, resp.text
    arrows = _arrows(resp.content)
    # a 16-arrow grid along the panel's longer side: 16 x 11 to 16 x 13 arrows
    assert 16 * 10 <= len(arrows) <= 16 * 14, len(arrows)
    # the key names the speed of its arrow, at t = 0 for this unsteady field
    assert b"current at t = 0 s: 0.2 m/s" in resp.content
    # still water (also as a zero current) draws no arrows
    for still in (None, {"x": 0, "y": 0}):
        resp = httpx.post(
            base_url + "/plot", params={"format": "svg"}, json=quick(still), timeout=120
        )
        assert resp.status_code == 200, resp.text
        assert _arrows(resp.content) == [] and b"m/s" not in resp.content


# ------------------------------------------------------------------------------- /current
def test_current_endpoint_samples_the_field(base_url: str) -> None:
    xs, ys, times = [-5.0, 0.0, 5.0, 12.5], [-2.0, 3.0, 11.0], [0.0, 2.5, 10.0]
    resp = httpx.post(
        base_url + "/current",
        json={"current": FIELD, "x": xs, "y": ys, "times": times},
        timeout=30,
    )
    assert resp.status_code == 200, resp.text
    out = resp.json()
    assert (out["t"], out["x"], out["y"]) == (times, xs, ys)
    assert (out["steady"], out["uniform"]) == (False, False)
    speeds = []
    for k, t in enumerate(times):
        assert len(out["vx"][k]) == len(out["vy"][k]) == len(xs) * len(ys)
        for j, y in enumerate(ys):
            for i, x in enumerate(xs):
                vx, vy = out["vx"][k][j * len(xs) + i], out["vy"][k][j * len(xs) + i]
                assert vx == pytest.approx(0.25 + 0.01 * y, abs=1e-15)
                assert vy == pytest.approx(0.1 * math.sin(0.5 * t) - 0.005 * x, abs=1e-15)
                speeds.append(math.hypot(vx, vy))
    assert out["max_speed"] == pytest.approx(max(speeds), rel=1e-15)


def test_current_endpoint_steady_field_and_bad_points(base_url: str) -> None:
    body = {"current": {"x": "1/x", "y": 0.1}, "x": [0.0, 2.0], "y": [1.0], "times": [0, 5, 10]}
    out = httpx.post(base_url + "/current", json=body, timeout=30).json()
    assert out["steady"] is True and out["uniform"] is False
    assert out["t"] == [0] and len(out["vx"]) == 1  # a steady field: one frame
    assert out["vx"] == [[None, 0.5]] and out["vy"] == [[0.1, 0.1]]  # 1/0 is not finite
    assert out["max_speed"] == pytest.approx(np.hypot(0.5, 0.1))


@pytest.mark.parametrize(
    ("body", "where"),
    [
        ({"current": {"x": "z"}, "x": [0], "y": [0], "times": [0]}, "current.x"),
        ({"current": {"y": "t" + " " * 500}, "x": [0], "y": [0], "times": [0]}, "current.y"),
        ({"current": {"x": "t"}, "x": [0.0] * 201, "y": [0], "times": [0]}, "x"),
        ({"current": {"x": "t"}, "x": [0], "y": [0], "times": []}, "times"),
        ({"current": {"x": "t"}, "x": [0.0] * 200, "y": [0.0] * 200, "times": [0] * 6}, "times"),
        ({"x": [0], "y": [0], "times": [0]}, "current"),
    ],
)
def test_current_endpoint_is_bounded_and_validated(
    base_url: str, body: dict[str, Any], where: str
) -> None:
    problem = assert_problem(httpx.post(base_url + "/current", json=body, timeout=30), 422)
    assert problem["detail"].startswith(where), problem["detail"]


# ---------------------------------------------------------------------------------- /jobs
def test_a_job_with_a_current_answers_as_plan_does(base_url: str) -> None:
    body = quick(nodes=30)
    body["tracking"] = {}
    body["options"]["reuse_solutions"] = False  # each solved afresh, not one from the other
    resp = httpx.post(base_url + "/jobs", json=body, timeout=30)
    assert resp.status_code == 202, resp.text
    job_id = resp.json()["id"]
    deadline = time.monotonic() + 120
    while (job := httpx.get(f"{base_url}/jobs/{job_id}", timeout=30).json())["status"] not in (
        "done",
        "failed",
        "cancelled",
    ):
        assert time.monotonic() < deadline, job["status"]
        time.sleep(0.2)
    assert job["status"] == "done", job["error"]
    result = job["result"]
    direct = plan(base_url, body)
    assert result.keys() == direct.keys()
    assert result["energy"] == pytest.approx(direct["energy"], rel=1e-6)
    for key in ("x", "y", "psi", "u", "v", "r"):
        np.testing.assert_allclose(
            result["trajectory"][key], direct["trajectory"][key], rtol=0, atol=1e-6
        )
    assert result["tracking"]["rms_position_error"] == pytest.approx(
        direct["tracking"]["rms_position_error"], rel=1e-3
    )
    # the still-water plan differs: the current reached the job's solve
    still = plan(base_url, quick(None, nodes=30))
    assert abs(still["energy"]["objective"] - result["energy"]["objective"]) > 0.05 * abs(
        still["energy"]["objective"]
    )
    # and its picture has the arrows
    svg = httpx.get(f"{base_url}/jobs/{job_id}/plot", params={"format": "svg"}, timeout=60)
    assert svg.status_code == 200 and len(_arrows(svg.content)) >= 160


# ------------------------------------------------------------------------------ live page
def test_page_draws_the_current_and_moves_it_with_time(base_url: str) -> None:
    """Plan case 1 in an unsteady current on the page: arrows on a grid, a key in m/s, and
    arrows that change as the time slider moves (the field depends on t)."""
    sync_api = pytest.importorskip("playwright.sync_api")
    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} is not installed")
    body = quick({"x": "0.25 + 0.01*y", "y": "0.2*sin(0.5*t) - 0.005*x"})
    errors: list[str] = []
    arrows = "#current path.current-arrow"
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(
            executable_path=str(CHROMIUM), args=["--no-sandbox", "--disable-gpu"]
        )
        try:
            page = browser.new_page(viewport={"width": 1500, "height": 1000})
            page.on("pageerror", lambda exc: errors.append(str(exc)))
            page.on("console", lambda msg: errors.append(msg.text) if msg.type == "error" else None)
            page.goto(base_url + "/")
            page.wait_for_function(
                "document.querySelector('#example option[value=case1]') !== null"
            )
            page.fill("#scenario", json.dumps(body))
            page.select_option("#method", "collocation")
            page.click("#plan")
            page.wait_for_function(
                "document.querySelector('#vehicle-path') !== null", timeout=60_000
            )
            at_0 = page.eval_on_selector_all(arrows, "ps => ps.map(p => p.getAttribute('d'))")
            assert 16 * 10 <= len(at_0) <= 16 * 14  # 16 along the 800 x 600 scene's width
            assert all(d.startswith("M") for d in at_0)
            assert "m/s" in (page.text_content("#current-key") or "")
            assert "0.25 + 0.01*y" in page.inner_text("#summary")
            page.eval_on_selector(
                "#slider",
                "s => { s.value = '500'; s.dispatchEvent(new Event('input', {bubbles: true})); }",
            )
            at_5 = page.eval_on_selector_all(arrows, "ps => ps.map(p => p.getAttribute('d'))")
            assert sum(a != b for a, b in zip(at_0, at_5, strict=True)) > 0.9 * len(at_0)
            # in still water the page draws no arrows
            page.fill("#scenario", json.dumps(quick(None)))
            page.click("#plan")
            page.wait_for_function(
                "document.querySelector('#summary').innerText.includes('optimal')"
                " && document.querySelector('#current') === null",
                timeout=60_000,
            )
        finally:
            browser.close()
    assert not errors, errors
