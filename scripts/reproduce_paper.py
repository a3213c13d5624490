"""Plan the paper's cases (examples/*.json) and compare with what the paper reports.

Writes docs/paper-reproduction.md and a picture per case in docs/img/<case>.png. Every plan is
made in this process with :func:`service.work.planning.run_plan` (the code behind POST
/plan), so the numbers are the service's. Run with ``make reproduce`` (or ``.venv/bin/python
scripts/reproduce_paper.py``).
"""

from __future__ import annotations

import argparse
import copy
import itertools
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from service.outputs.plotting import interpolate, obstacle_positions, render_plan
from service.work.planning import run_plan
from solvers.model.problem import ProblemError

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
DOCS = ROOT / "docs"
IMG = DOCS / "img"
#: Half-width (s) of the window around a reported time in which the paper's reported vehicle
#: position is checked against the obstacles: more than half a turn of the fast obstacles
#: (60 rad/s: 0.052 s; 100 rad/s: 0.031 s), so every phase of them is seen.
WINDOW = 0.06

Point = tuple[float, float]


@dataclass(frozen=True)
class PaperCase:
    """What the paper reports for one case (its tables, BRIEF section 6)."""

    title: str
    energy: float  # E of eq. (31), J
    #: time -> (obstacle positions in the example's order, vehicle position)
    table: dict[float, tuple[list[Point], Point]]
    clearance_note: str
    notes: list[str] = field(default_factory=list)


PAPER: dict[str, PaperCase] = {
    "case1": PaperCase(
        title="Case 1: one moving obstacle, |X| <= 700 N",
        energy=9538.0,
        table={
            2.5: ([(5.2, 5.7)], (2.1, 0.6)),
            5.0: ([(10.5, 0.5)], (5.3, 2.2)),
            7.5: ([(15.7, -4.7)], (8.5, 7.5)),
            10.0: ([(21.0, -10.0)], (10.0, 10.0)),
        },
        clearance_note="the paper does not state the minimum distance a; we use 4 m",
    ),
    "case2": PaperCase(
        title="Case 2: two moving obstacles, one circling at 60 rad/s",
        energy=13123.0,
        table={
            2.5: ([(-5.5, 22.5), (9.4, 6.57)], (1.5, 2.0)),
            5.0: ([(-43.0, 90.0), (7.96, 6.0)], (3.7, 7.8)),
            7.5: ([(-105.5, 202.5), (6.53, 6.63)], (7.5, 13.5)),
            10.0: ([(-193.0, 360.0), (6.0, 8.08)], (10.0, 12.0)),
        },
        clearance_note="a = 3 m (ob1) and 4 m (ob2), as the paper states",
        notes=[
            "Why our optimum is so costly: ob2 circles (8, 8) at radius 2 m and 60 rad/s (one "
            "turn in 0.105 s) with a = 4 m, and the goal (10, 12) is 4.47 m from (8, 8). ob2 "
            "passes 2.47 m from the goal every turn, so the goal is clear only in the instants "
            "when ob2 is on the far side. A plan clear in continuous time must reach the goal, "
            "at rest, inside such an instant, coming from at least 1.5 m away a few hundredths "
            "of a second earlier: the inputs peak near 1e6 N in the last tenth of a second (see "
            "the inputs panel). That is the true optimum of the stated problem with unbounded "
            "inputs, not a defect of the solver; the paper's 13123 J is the cost of a plan "
            "that is not clear (findings above).",
            "The indirect cross-check did not converge on this case (see the warning); the "
            "collocation plan is verified on its own: clearance on continuous time and "
            "re-simulation of its controls.",
        ],
    ),
    "case3": PaperCase(
        title="Case 3: three moving obstacles, one oscillating at 100 rad/s",
        energy=16039.0,
        table={
            2.5: ([(0.43, 3.0), (5.0, -5.8), (9.0, -2.5)], (1.0, -0.75)),
            5.0: ([(1.5, -2.0), (5.0, -2.8), (9.0, 1.0)], (3.9, 9.8)),
            7.5: ([(5.82, -7.0), (5.0, 4.47), (9.0, 4.5)], (8.3, 3.87)),
            10.0: ([(20.13, -12.0), (5.0, 4.96), (9.0, 8.0)], (10.0, 6.0)),
        },
        clearance_note="a = 6, 4 and 3 m, as the paper states",
        notes=[
            "ob1's x positions in the paper's table do not follow its law 0.5 t^2 (the y "
            "positions do; the brief's erratum 5): distances are given to both.",
            "ob2 oscillates along x = 5 between y = -6 and 6 at 100 rad/s (a period of "
            "0.063 s), so with a = 4 m it sweeps the strip 1 < x < 9 for -10 < y < 10 about "
            "16 times a second: any path from x = 0 to x = 10 must cross that strip outside "
            "|y| < 10 or time each crossing to the oscillation.",
        ],
    ),
    "ics": PaperCase(
        title="ICS case: one static and one moving obstacle (the paper's neural-network method)",
        energy=12773.0,
        table={
            2.5: ([(6.0, 8.0), (2.5, 5.1)], (3.0, 4.0)),
            5.0: ([(6.0, 8.0), (0.0, 10.5)], (5.8, 5.7)),
            7.5: ([(6.0, 8.0), (-2.5, 15.75)], (8.3, 8.9)),
            10.0: ([(6.0, 8.0), (-5.0, 21.0)], (10.2, 13.1)),
        },
        clearance_note="the paper does not state the minimum distances; we use 2 m (static) "
        "and 1 m (moving)",
        notes=[
            "The paper's ICS plan ends at (10.2, 13.1), not at the goal (10, 13): the network's "
            "costate guess is integrated once, without correction. Ours ends at the goal.",
            "The paper's table places the moving obstacle at (2.5, 5.1), (0, 10.5), "
            "(-2.5, 15.75), (-5, 21) at 2.5, 5, 7.5, 10 s: that is (5 - t, 2.1 t) (within "
            "0.15 m), half the speed of the stated law (5 - 2 t, 4.25 t). We plan with the "
            "stated law; the distances above are given to both.",
        ],
    ),
}

#: A variant of case 3 that can be planned: ob3's clearance lowered to 2 m, below the goal's
#: 2.236 m distance from ob3's centre at t = T. Not the paper's problem; shown for the picture.
VARIANTS: dict[str, tuple[str, str]] = {
    "case3-a2": ("case3", "case 3 with ob3's clearance lowered from 3 m to 2 m"),
}


def fmt_point(p: Point | tuple[Any, Any]) -> str:
    return f"({float(p[0]):.2f}, {float(p[1]):.2f})"


def fmt(value: float | None, digits: int = 4) -> str:
    if value is None or not math.isfinite(value):
        return "n/a"
    a = abs(value)
    if a != 0 and (a >= 1e6 or a < 1e-3):
        return f"{value:.{digits - 1}e}"
    return f"{value:.{digits}g}"


def plan_case(body: dict[str, Any]) -> tuple[dict[str, Any] | None, str | None, float]:
    """(plan, None, seconds) or (None, the 422 detail the service would send, seconds)."""
    started = time.perf_counter()
    try:
        plan = run_plan(copy.deepcopy(body))
    except ProblemError as exc:
        loc = ".".join(str(p) for p in exc.loc)
        return None, f"{loc}: {exc.message}", time.perf_counter() - started
    return plan, None, time.perf_counter() - started


def min_distance_near(
    point: Point, ob: dict[str, Any], t: float, horizon: float
) -> tuple[float, float]:
    """Least distance from a fixed point to an obstacle's centre over [t - WINDOW, t + WINDOW]
    (within [0, T]), and when."""
    times = np.linspace(max(0.0, t - WINDOW), min(horizon, t + WINDOW), 4001)
    ((ox, oy),) = obstacle_positions([ob], times)
    dist = np.hypot(ox - point[0], oy - point[1])
    k = int(np.argmin(dist))
    return float(dist[k]), float(times[k])


def paper_speeds(body: dict[str, Any], paper: PaperCase) -> dict[float, float]:
    """The paper's vehicle's mean speed on the reported legs next to each reported time (m/s):
    start -> 2.5 s -> 5 s -> 7.5 s -> 10 s, the larger of the two legs."""
    points = [(0.0, (float(body["start"]["x"]), float(body["start"]["y"])))]
    points += [(t, veh) for t, (_, veh) in sorted(paper.table.items())]
    legs = [math.dist(p, q) / (tq - tp) for (tp, p), (tq, q) in itertools.pairwise(points)]
    out = {}
    for i, (t, _) in enumerate(points[1:]):
        out[t] = max(legs[i], legs[i + 1] if i + 1 < len(legs) else 0.0)
    return out


def paper_checks(name: str, body: dict[str, Any], paper: PaperCase) -> tuple[list[str], list[str]]:
    """Markdown rows checking the paper's reported positions against its own obstacles, and
    findings (sentences) where its vehicle comes inside a keep-out."""
    horizon = float(body["horizon"])
    obstacles = body["obstacles"]
    speeds = paper_speeds(body, paper)
    rows = []
    findings = []
    for t, (obs_paper, veh) in paper.table.items():
        laws = obstacle_positions(obstacles, np.asarray([t]))
        for k, ob in enumerate(obstacles):
            law = (float(laws[k][0][0]), float(laws[k][1][0]))
            table_pos = obs_paper[k]
            a = float(ob["clearance"])
            d_law = math.dist(veh, law)
            d_table = math.dist(veh, table_pos)
            d_near, t_near = min_distance_near(veh, ob, t, horizon)
            off = math.dist(law, table_pos)
            if min(d_law, d_table) < a:
                which = (
                    "both are"
                    if max(d_law, d_table) < a
                    else ("the law's is" if d_law < a else "the reported one is")
                )
                verdict = "inside at t"
                findings.append(
                    f"at t = {t:g} s the paper's vehicle {fmt_point(veh)} is inside "
                    f"{ob['name']}'s keep-out (a = {a:g} m): {d_table:.2f} m from the "
                    f"obstacle's position as the paper reports it {fmt_point(table_pos)} and "
                    f"{d_law:.2f} m from its law's {fmt_point(law)} ({which} inside)"
                )
            elif d_near < a and (a - d_near) / max(abs(t_near - t), 1e-12) <= speeds[t]:
                dt = abs(t_near - t)
                escape = (a - d_near) / max(dt, 1e-12)
                verdict = (
                    f"undecided: escaping needs {escape:.1f} m/s, the paper's mean is "
                    f"{speeds[t]:.1f} m/s"
                )
            elif d_near < a:
                dt = abs(t_near - t)
                escape = (a - d_near) / dt if dt > 0 else math.inf
                verdict = f"inside within {dt:.3f} s unless faster than {escape:.1f} m/s"
                findings.append(
                    f"at t = {t:g} s the paper's vehicle {fmt_point(veh)} is {d_law:.2f} m from "
                    f"{ob['name']}, but {ob['name']} passes {d_near:.2f} m from that point at "
                    f"t = {t_near:.3f} s (a = {a:g} m): to be clear the vehicle would have to "
                    f"move {a - d_near:.2f} m in {dt:.3f} s, {escape:.1f} m/s, while the paper's "
                    f"own positions give it {speeds[t]:.2f} m/s on average there"
                )
            else:
                verdict = "clear"
            rows.append(
                f"| {t:g} | {fmt_point(veh)} | {ob['name']} | {fmt_point(table_pos)} | "
                f"{fmt_point(law)} | {off:.2f} | {d_table:.2f} | {d_law:.2f} | {d_near:.2f} | "
                f"{a:g} | {verdict} |"
            )
    return rows, findings


def comparison_rows(body: dict[str, Any], plan: dict[str, Any], paper: PaperCase) -> list[str]:
    traj = plan["trajectory"]
    times = np.asarray(sorted(paper.table))
    vx = interpolate(traj["t"], traj["x"], times)
    vy = interpolate(traj["t"], traj["y"], times)
    laws = obstacle_positions(body["obstacles"], times)
    rows = []
    for i, t in enumerate(times):
        obs_paper, veh = paper.table[float(t)]
        ours = (float(vx[i]), float(vy[i]))
        obs = ", ".join(
            f"{ob['name']} {fmt_point((laws[k][0][i], laws[k][1][i]))}"
            for k, ob in enumerate(body["obstacles"])
        )
        paper_obs = ", ".join(fmt_point(p) for p in obs_paper)
        rows.append(
            f"| {t:g} | {fmt_point(veh)} | {fmt_point(ours)} | {math.dist(veh, ours):.2f} | "
            f"{paper_obs} | {obs} |"
        )
    return rows


def clearance_rows(plan: dict[str, Any]) -> list[str]:
    return [
        f"| {c['name']} | {c['required']:g} | {c['min_distance']:.6f} | {c['at_time']:.3f} | "
        f"{c['lower_bound']:.6f} | {'yes' if c['satisfied'] else 'NO'} |"
        for c in plan["clearance"]
    ]


def energy_rows(plan: dict[str, Any], paper: PaperCase | None) -> list[str]:
    e = plan["energy"]
    paper_e = f"{paper.energy:g} J" if paper else "n/a"
    return [
        f"| objective, integral (X^2+Y^2+Z^2) dt (eq. 15) | {fmt(e['objective'], 7)} N^2 s | "
        "not reported |",
        f"| paper_work, eq. (31) | {fmt(e['paper_work'], 6)} J | {paper_e} |",
        f"| mechanical_work, integral (X u + Y v + Z r) dt | {fmt(e['mechanical_work'], 6)} J | "
        "not reported |",
        f"| positive_work | {fmt(e['positive_work'], 6)} J | not reported |",
    ]


def solver_lines(plan: dict[str, Any], seconds: float) -> list[str]:
    s = plan.get("solver") or {}
    lines = [f"* status `{plan['status']}`: {plan['message']}"]
    lines.append(f"* planned in {seconds:.1f} s in this process (method `{plan['method']}`)")
    gap = s.get("dynamics_max_position_gap")
    if gap is not None:
        lines.append(
            f"* the controls re-simulated by an independent integrator stay within "
            f"{fmt(gap, 3)} m of the trajectory"
        )
    cc = plan.get("cross_check")
    if cc:
        lines.append(
            "* the indirect (Pontryagin) solution agrees: objective "
            f"{fmt(cc['indirect_objective'], 7)} against {fmt(cc['collocation_objective'], 7)} "
            f"(relative gap {fmt(cc['relative_gap'], 2)}), paths at most "
            f"{fmt(cc['max_position_gap'], 2)} m apart"
        )
    for w in plan.get("warnings") or []:
        lines.append(f"* warning: {w}")
    return lines


def differences(
    name: str, plan: dict[str, Any] | None, paper: PaperCase, findings: list[str]
) -> list[str]:
    """What differs and why, in words, from the numbers computed above."""
    out = []
    if plan is not None:
        pw = plan["energy"]["paper_work"]
        ratio = pw / paper.energy
        if ratio < 1:
            out.append(
                f"Our plan needs {fmt(pw, 5)} J by the paper's own measure (eq. 31), "
                f"{100 * (1 - ratio):.0f}% less than the paper's {paper.energy:g} J, and its "
                "clearance holds in continuous time (table above): with these clearances the "
                "paper's plan is not the optimum of the problem, and ours is verified (and "
                "cross-checked where the indirect method converged)."
            )
        else:
            out.append(
                f"Our plan needs {fmt(pw, 5)} J by eq. (31), {ratio:.3g} times the paper's "
                f"{paper.energy:g} J. The paper's cheaper plan does not keep its clearance "
                "(checks above), so it solves an easier problem than the one stated."
            )
    out.extend(f"The paper's own positions: {f}." for f in findings)
    out.extend(paper.notes)
    return out


def write_case(
    name: str, body: dict[str, Any], paper: PaperCase, lines: list[str], variant: bool = False
) -> dict[str, Any]:
    plan, refused, seconds = plan_case(body)
    summary: dict[str, Any] = {"name": name, "refused": refused, "paper_e": paper.energy}
    heading = f"## {name}: {paper.title}" if not variant else f"## {name}: {VARIANTS[name][1]}"
    lines += [heading, ""]
    if not variant:
        lines += [f"Request: `examples/{name}.json`; {paper.clearance_note}.", ""]
    else:
        lines += [
            "Not a case of the paper: the paper's case 3 with the one change that makes its "
            "goal admissible, to show what a plan among these obstacles looks like. Note that "
            "eq. (31) is not a work: here it is negative while the mechanical work is "
            "positive.",
            "",
        ]
    if refused is not None:
        lines += [
            "**The service refuses this case with 422** (problem+json), before solving:",
            "",
            f"> {refused}",
            "",
        ]
    if plan is not None:
        IMG.mkdir(parents=True, exist_ok=True)
        (IMG / f"{name}.png").write_bytes(render_plan(body, plan, "png"))
        summary.update(plan=plan)
        lines += [f"![{name}](img/{name}.png)", ""]
        lines += [*solver_lines(plan, seconds), ""]
        if not variant:
            lines += [
                "Positions at the paper's times: the paper's vehicle beside ours, the obstacles "
                "as the paper reports them and as their laws place them.",
                "",
                "| t (s) | paper's vehicle | our vehicle | apart (m) | paper's obstacles | "
                "obstacles (laws) |",
                "|---|---|---|---|---|---|",
                *comparison_rows(body, plan, paper),
                "",
            ]
        lines += [
            "| energy | ours | paper |",
            "|---|---|---|",
            *energy_rows(plan, None if variant else paper),
            "",
            "Our clearance, minimum over continuous time on [0, T] (`lower_bound` is certified):",
            "",
            "| obstacle | required (m) | min distance (m) | at t (s) | lower bound (m) | holds |",
            "|---|---|---|---|---|---|",
            *clearance_rows(plan),
            "",
        ]
    if variant:
        return summary
    rows, findings = paper_checks(name, body, paper)
    lines += [
        "The paper's reported vehicle positions against its obstacles: the distance from the "
        "paper's vehicle to each obstacle as the paper reports it and as the obstacle's law "
        f"places it at the same time; and the least distance from that point to the obstacle "
        f"within {WINDOW:g} s either side (more than half a turn of the fast obstacles), which "
        "the vehicle escapes only by moving away fast enough. `off` is how far the paper's "
        "reported obstacle position is from its own law.",
        "",
        "| t (s) | paper's vehicle | obstacle | paper's position | law's position | off (m) | "
        f"to paper's (m) | to law's (m) | least within {WINDOW:g} s (m) | a (m) | verdict |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
        *rows,
        "",
        "What differs and why:",
        "",
    ]
    lines += [f"* {d}" for d in differences(name, plan, paper, findings)]
    if refused is not None:
        lines += [
            "* As stated, the case has no admissible plan: the goal itself is inside a keep-out "
            "at t = T, so no path can end there clear of the obstacle. The paper's plan ends at "
            "the goal, so it violates that clearance (its own table shows the goal (10, 6) "
            "2.24 m from ob3 at (9, 8) at t = 10 s, with a = 3 m).",
        ]
    lines.append("")
    summary["findings"] = findings
    return summary


#: Case 1's clearance is not stated in the paper: the same case planned with larger ones.
CASE1_CLEARANCES = (5.0, 6.0)


def clearance_sensitivity(body: dict[str, Any]) -> list[str]:
    """Case 1 planned (collocation) with other clearances: is the paper's E explained by one?"""
    rows = []
    works: list[float] = []
    for a in CASE1_CLEARANCES:
        variant = copy.deepcopy(body)
        variant["obstacles"][0]["clearance"] = a
        variant["method"] = "collocation"
        plan, refused, _ = plan_case(variant)
        if plan is None:
            rows.append(f"| {a:g} | 422: {refused} | | |")
            continue
        e = plan["energy"]
        if plan["status"] == "optimal":
            works.append(float(e["paper_work"]))
        rows.append(
            f"| {a:g} | {plan['status']} | {fmt(e['objective'], 5)} | {fmt(e['paper_work'], 5)} |"
        )
    paper_e = PAPER["case1"].energy
    if len(works) == len(CASE1_CLEARANCES) and max(works) < paper_e:
        verdict = (
            f"Even with a = {CASE1_CLEARANCES[-1]:g} m our plan needs less by eq. (31) than the "
            f"paper's {paper_e:g} J, so the unstated clearance does not explain the difference."
        )
    else:
        verdict = "The unstated clearance may account for part of the difference."
    return [
        "The paper does not state case 1's clearance. The same case with larger ones "
        "(collocation):",
        "",
        "| a (m) | status | objective (N^2 s) | paper_work (J) |",
        "|---|---|---|---|",
        *rows,
        "",
        verdict,
        "",
    ]


def law_notes(body: dict[str, Any], paper: PaperCase) -> list[str]:
    """Where the paper's reported obstacle positions depart from its own laws (> 0.1 m)."""
    out = []
    for k, ob in enumerate(body["obstacles"]):
        worst = 0.0
        for t, (obs_paper, _) in paper.table.items():
            ((ox, oy),) = obstacle_positions([ob], np.asarray([t]))
            worst = max(worst, math.dist(obs_paper[k], (float(ox[0]), float(oy[0]))))
        if worst > 0.1:
            out.append(
                f"{ob['name']} (x = {ob['x']}, y = {ob['y']}): the paper's table is up to "
                f"{worst:.2f} m from the law"
            )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("cases", nargs="*", help="example names (default: the paper's cases)")
    args = parser.parse_args()
    names = args.cases or list(PAPER)
    lines = [
        "# Reproducing the paper's cases",
        "",
        "Generated by `make reproduce` (`scripts/reproduce_paper.py`): each case in `examples/` "
        "is planned in-process by `service.work.planning.run_plan`, the code behind `POST /plan`, "
        "and compared with the positions and energies the paper reports (Sayyaadi & Babakhani; "
        "tables in the project's paper brief). Pictures: vehicle path (blue), obstacle paths with "
        "their keep-out circles at T/4, T/2, 3T/4 and T (2.5, 5, 7.5, 10 s), matching markers for "
        "the vehicle at the same times, and the inputs X, Y, Z against time.",
        "",
        "Units: the objective (eq. 15) is in N^2 s; the paper's E (eq. 31) is compared with our "
        "`paper_work`, the same integral X dx + Y dy + Z dpsi evaluated on our plan. "
        "`mechanical_work` is the true work of the inputs, integral (X u + Y v + Z r) dt.",
        "",
    ]
    summaries = []
    body_lines: list[str] = []
    for name in names:
        body = json.loads((EXAMPLES / f"{name}.json").read_text())
        paper = PAPER[name]
        print(f"planning {name} ...", flush=True)
        summary = write_case(name, body, paper, body_lines)
        summary["law_notes"] = law_notes(body, paper)
        summaries.append(summary)
        for lawnote in summary["law_notes"]:
            body_lines.insert(len(body_lines) - 1, f"* The paper's table: {lawnote}.")
        if name == "case1":
            body_lines += clearance_sensitivity(body)
    if not args.cases:
        for name, (base, _) in VARIANTS.items():
            body = json.loads((EXAMPLES / f"{base}.json").read_text())
            body["obstacles"][2]["clearance"] = 2.0
            body["method"] = "collocation"
            print(f"planning {name} ...", flush=True)
            write_case(name, body, PAPER[base], body_lines, variant=True)

    lines += [
        "## Summary",
        "",
        "| case | ours: status | objective (N^2 s) | paper_work (J) | paper's E (J) | "
        "our min distance / required |",
        "|---|---|---|---|---|---|",
    ]
    for s in summaries:
        plan = s.get("plan")
        if plan is None:
            lines.append(f"| {s['name']} | 422: {s['refused']} | | | {s['paper_e']:g} | |")
            continue
        clear = "; ".join(
            f"{c['name']} {c['min_distance']:.3f} / {c['required']:g}" for c in plan["clearance"]
        )
        lines.append(
            f"| {s['name']} | {plan['status']} | {fmt(plan['energy']['objective'], 4)} | "
            f"{fmt(plan['energy']['paper_work'], 5)} | {s['paper_e']:g} | {clear} |"
        )
    lines += ["", *body_lines]
    DOCS.mkdir(parents=True, exist_ok=True)
    out = DOCS / "paper-reproduction.md"
    out.write_text("\n".join(lines).rstrip() + "\n")
    print(f"wrote {out.relative_to(ROOT)} and {IMG.relative_to(ROOT)}/*.png")


if __name__ == "__main__":
    main()
