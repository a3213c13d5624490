"""Routes around static zones for the multi-start: shortest paths in a visibility graph.

The free space's structure gives the starts: the static obstacles' outlines
(:meth:`~solvers.obstacles.base.Obstacle.outline`: a zone widened beyond its clearance, the
operating region's outside) are joined, and the start, the goal and the outlines' vertices are
the nodes of a visibility graph (two nodes are joined when the segment between them stays out
of every outline; lengths as weights). Its shortest path is the first route. For each part of
each zone one more: the shortest path that passes that part on the other side, found in the
graph doubled by the parity of crossings of a ray from a point inside the part (a path's side
of the part is its parity). A narrow channel that the straight line misses is found this way
when it is wider than the outlines leave.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from shapely.geometry.base import BaseGeometry

from solvers.model.problem import Problem

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
Route = tuple[str, tuple[tuple[float, float], ...]]

#: vertices of the outlines kept after simplification (the graph has about this many nodes).
MAX_NODES = 160


def _blocked(problem: Problem) -> BaseGeometry | None:
    outlines = [g for ob in problem.obstacles if (g := ob.outline()) is not None]
    if not outlines:
        return None
    blocked = shapely.union_all(outlines)
    # the start and goal may lie in an outline's widening: open a disk about each
    for p in (problem.start, problem.goal):
        point = shapely.Point(p[0], p[1])
        d = min(float(ob.distances(np.array([[p[0]], [p[1]]]), np.zeros(1))[0])
                for ob in problem.obstacles if ob.outline() is not None)  # fmt: skip
        if d > 0 and blocked.covers(point):
            blocked = blocked.difference(point.buffer(0.9 * d, quad_segs=4))
    return blocked


def _nodes(blocked: BaseGeometry, problem: Problem) -> FloatArray:
    tol = 0.0
    rings: list[FloatArray] = []
    for _ in range(8):
        simple = blocked.simplify(tol) if tol else blocked
        rings = [np.asarray(r.coords, dtype=float)[:-1] for r in _rings(simple)]
        if sum(len(r) for r in rings) <= MAX_NODES:
            break
        x0, y0, x1, y1 = blocked.bounds
        tol = max(2 * tol, 1e-3 * max(x1 - x0, y1 - y0))
    ends = np.array([problem.start[:2], problem.goal[:2]], dtype=float)
    return np.vstack([ends, *rings]) if rings else ends


def _rings(geometry: BaseGeometry) -> list[BaseGeometry]:
    out = []
    for poly in getattr(geometry, "geoms", [geometry]):
        if poly.geom_type != "Polygon" or poly.is_empty:
            continue
        out.append(poly.exterior)
        out.extend(poly.interiors)
    return out


def _visibility(nodes: FloatArray, blocked: BaseGeometry) -> tuple[IntArray, FloatArray]:
    """Pairs (i, j), i < j, of mutually visible nodes, shape (k, 2), and their lengths (k,)."""
    inner = blocked.buffer(-1e-6 * (1 + _extent(blocked)))
    shapely.prepare(inner)
    i, j = np.triu_indices(len(nodes), 1)
    segs = shapely.linestrings(np.stack([nodes[i], nodes[j]], axis=1))
    ok = ~shapely.intersects(inner, segs)
    pairs = np.stack([i[ok], j[ok]], axis=1).astype(np.intp)
    return pairs, np.hypot(*(nodes[pairs[:, 1]] - nodes[pairs[:, 0]]).T)


def _extent(g: BaseGeometry) -> float:
    x0, y0, x1, y1 = g.bounds
    return float(max(x1 - x0, y1 - y0))


def _crosses_ray(nodes: FloatArray, pairs: IntArray, r: tuple[float, float]) -> FloatArray:
    """Whether each segment crosses the ray from r towards +x."""
    a, b = nodes[pairs[:, 0]], nodes[pairs[:, 1]]
    straddle = (a[:, 1] > r[1]) != (b[:, 1] > r[1])
    with np.errstate(divide="ignore", invalid="ignore"):
        x = a[:, 0] + (r[1] - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
    return straddle & (x > r[0])


def _shortest(n: int, pairs: IntArray, lengths: FloatArray, flips: FloatArray | None,
              want: int) -> list[int] | None:  # fmt: skip
    """Node indices of the shortest path 0 -> 1 (in the graph doubled by ``flips`` when given,
    ending at parity ``want``), None if there is none."""
    u, v = pairs[:, 0], pairs[:, 1]
    if flips is None:
        rows, cols, w, size, target = [u, v], [v, u], [lengths, lengths], n, 1
    else:
        f = flips.astype(int)
        rows = [u, v, u + n, v + n]
        cols = [v + n * f, u + n * f, v + n * (1 - f), u + n * (1 - f)]
        w, size, target = [lengths] * 4, 2 * n, 1 + n * want
    ij = (np.concatenate(rows).astype(np.intp), np.concatenate(cols).astype(np.intp))
    graph: Any = csr_matrix((np.concatenate(w), ij), shape=(size, size))
    dist, pred = dijkstra(graph, directed=True, indices=[0], return_predecessors=True)
    dist, pred = dist[0], pred[0]
    if not np.isfinite(dist[target]):
        return None
    path, k = [], int(target)
    while k >= 0:
        path.append(k % n)
        k = int(pred[k])
    return path[::-1]


def routes(problem: Problem, limit: int) -> list[Route]:
    """Up to ``limit`` polylines (start to goal, m) around the static obstacles: the shortest,
    then one per zone part on its other side; [] without static obstacles."""
    if limit <= 0:
        return []
    blocked = _blocked(problem)
    if blocked is None or blocked.is_empty:
        return []
    nodes = _nodes(blocked, problem)
    pairs, lengths = _visibility(nodes, blocked)
    first = _shortest(len(nodes), pairs, lengths, None, 0)
    if first is None:
        return []
    found: list[Route] = [("route", tuple(map(tuple, nodes[first].tolist())))]
    seg = np.array([[first[i], first[i + 1]] for i in range(len(first) - 1)], dtype=np.intp)
    for ob in problem.obstacles:
        anchors = ob.anchors()
        for k, (cx, cy) in enumerate(anchors.T):
            if len(found) >= limit:
                return found
            flips = _crosses_ray(nodes, pairs, (cx, cy))
            side = int(np.sum(_crosses_ray(nodes, seg, (cx, cy)))) % 2
            other = _shortest(len(nodes), pairs, lengths, flips, 1 - side)
            if other is None:
                continue
            line = tuple(map(tuple, nodes[other].tolist()))
            name = ob.name if anchors.shape[1] == 1 else f"{ob.name}[{k}]"
            if all(line != r for _, r in found):
                found.append((f"route:{name}:other side", line))
    return found[:limit]
