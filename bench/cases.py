"""Problems of the benchmark: the paper's examples, variants, and random scenarios.

The examples are read from examples/*.json and built by the service's own request path
(:func:`service.work.planning.build_problem`), so the in-process figures solve exactly what an HTTP
request with that body solves.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from solvers.model.problem import Problem, ProblemError, check_problem
from solvers.motion import compile_law
from solvers.obstacles import moving_circle

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"


def request_body(name: str, method: str = "collocation") -> dict[str, Any]:
    """The request body of examples/<name>.json with ``method`` set."""
    body: dict[str, Any] = json.loads((EXAMPLES / f"{name}.json").read_text())
    body["method"] = method
    return body


def example(name: str) -> Problem:
    """The Problem of examples/<name>.json, built as the service builds it."""
    from schemas.plan import PlanRequest
    from service.work.planning import build_problem

    return build_problem(PlanRequest.model_validate(request_body(name)))


def obstacle_free(name: str = "case1") -> Problem:
    """The example without its obstacles (the X bound, 700 N on case 1, stays)."""
    return replace(example(name), obstacles=())


def spread_obstacles(count: int, clearance: float = 0.5, offset: float = 0.45) -> Problem:
    """Case 1's start, goal, horizon and X bound with ``count`` small, slowly drifting
    obstacles spread along the straight line, alternately either side of it, each centre
    ``offset`` m off the line (less than its clearance, so every one deflects the path a
    little) and drifting at 0.07 m/s. The gaps between them stay wide: the problem is
    feasible for up to 8 obstacles and more."""
    base = example("case1")
    start, goal = base.start_array[:2], base.goal_array[:2]
    d = goal - start
    normal = np.array([-d[1], d[0]]) / float(np.hypot(*d))
    obstacles = []
    for k in range(count):
        s = (k + 1) / (count + 1)
        side = 1.0 if k % 2 == 0 else -1.0
        cx, cy = start + s * d + side * offset * normal
        obstacles.append(
            moving_circle(
                f"o{k + 1}",
                compile_law(f"{cx:.6f} + 0.05*t"),
                compile_law(f"{cy:.6f} - 0.05*t"),
                clearance,
            )
        )
    problem = replace(base, obstacles=tuple(obstacles))
    check_problem(problem)
    return problem


def random_scenario(rng: np.random.Generator, index: int) -> Problem:
    """A random problem: start at rest at the origin, goal at rest 8-14 m away, T = 10 s,
    |X| <= 700 N, and 1-4 obstacles moving on straight lines at 0.3-1.5 m/s, each crossing
    the straight start-goal line near where the vehicle would be at that time, clearance
    0.8-2 m. Draws again if a start or goal is inside a keep-out."""
    horizon = 10.0
    for _ in range(100):
        dist = rng.uniform(8.0, 14.0)
        angle = rng.uniform(0.0, 0.5 * math.pi)
        goal = (dist * math.cos(angle), dist * math.sin(angle), 0.0, 0.0, 0.0, 0.0)
        obstacles = []
        for j in range(int(rng.integers(1, 5))):
            s = rng.uniform(0.25, 0.75)
            cx, cy = s * goal[0], s * goal[1]
            speed = rng.uniform(0.3, 1.5)
            heading = rng.uniform(0.0, 2 * math.pi)
            vx, vy = speed * math.cos(heading), speed * math.sin(heading)
            tc = s * horizon
            obstacles.append(
                moving_circle(
                    f"r{index}o{j + 1}",
                    compile_law(f"{cx:.6f} + {vx:.6f}*(t - {tc:.6f})"),
                    compile_law(f"{cy:.6f} + {vy:.6f}*(t - {tc:.6f})"),
                    float(rng.uniform(0.8, 2.0)),
                )
            )
        problem = Problem(
            start=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
            goal=goal,
            horizon=horizon,
            obstacles=tuple(obstacles),
            limits=(700.0, None, None),
        )
        try:
            check_problem(problem)
        except ProblemError:
            continue
        return problem
    raise RuntimeError("no admissible random scenario in 100 draws")
