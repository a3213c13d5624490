"""What a process remembers between plans: exact repeats and solutions of a scenario.

:data:`REPEATS` keeps the verified plan each problem ended with (its mesh, NLP solution and
clearance margins), keyed by everything that decides the plan (:func:`repeat_key`): an exact
repeat is confirmed from it instead of searched again. :data:`MEMORY` keeps, per NLP structure
and scenario (:func:`scenario_key`), the last converged solution of every homotopy class, for
``reuse_solutions="scenario"`` (a replanning loop: start and goal may change), and which class
each guess converged to. Both are bounded LRUs and thread-safe.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Hashable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from solvers.direct.backend import NlpOutcome
from solvers.direct.collocation import StructureKey, transcription
from solvers.direct.search.options import PlanOptions
from solvers.model.problem import Problem

FloatArray = NDArray[np.float64]


# ---------------------------------------------------------------------------- scenario memory
@dataclass(frozen=True)
class Remembered:
    """A converged solution kept as a warm start for later plans of the same structure."""

    homotopy: tuple[int, ...]
    outcome: NlpOutcome
    margins: FloatArray
    start: tuple[float, ...]
    goal: tuple[float, ...]


#: What the memory is keyed by: the NLP structure and the scenario (see scenario_key).
MemoryKey = tuple[StructureKey, Hashable]


def scenario_key(problem: Problem) -> Hashable:
    """What must not change for a remembered solution to be reused: the horizon, the limits,
    the current, the obstacles (each one's identity: e.g. motion laws and clearance) and a
    stand-on course's cost. Start and goal may (a replanning loop)."""
    return (
        problem.horizon,
        problem.limits,
        problem.water,
        tuple((ob.kind, ob.identity()) for ob in problem.obstacles),
        problem.course_keeping,
    )


class SolutionMemory:
    """Per process: for each NLP structure and scenario (bounded LRU), the last converged
    solution of every
    homotopy class found on it (the full mesh with the clearance margins the plan was verified
    with; the coarse screening mesh too), and which class each initial guess converged to.
    Thread-safe (a Dask worker may run plans in threads)."""

    def __init__(self, structures: int = 16, classes: int = 8) -> None:
        self._data: OrderedDict[MemoryKey, dict[tuple[int, ...], Remembered]] = OrderedDict()
        self._dest: OrderedDict[tuple[MemoryKey, str], tuple[int, ...]] = OrderedDict()
        self._structures = structures
        self._classes = classes
        self._lock = threading.Lock()

    def get(self, key: MemoryKey) -> list[Remembered]:
        """The solutions kept for ``key``, best objective first."""
        with self._lock:
            entries = self._data.get(key)
            if entries is None:
                return []
            self._data.move_to_end(key)
            return sorted(entries.values(), key=lambda r: r.outcome.objective)

    def put(self, key: MemoryKey, item: Remembered) -> None:
        with self._lock:
            entries = self._data.setdefault(key, {})
            self._data.move_to_end(key)
            entries.pop(item.homotopy, None)
            entries[item.homotopy] = item
            while len(entries) > self._classes:
                entries.pop(next(iter(entries)))
            while len(self._data) > self._structures:
                self._data.popitem(last=False)

    def destination(self, key: MemoryKey, guess: str) -> tuple[int, ...] | None:
        """The homotopy class the guess ``guess`` converged to last time on this structure."""
        with self._lock:
            return self._dest.get((key, guess))

    def put_destination(self, key: MemoryKey, guess: str, cls: tuple[int, ...]) -> None:
        with self._lock:
            self._dest[(key, guess)] = cls
            self._dest.move_to_end((key, guess))
            while len(self._dest) > 8 * self._structures * self._classes:
                self._dest.popitem(last=False)

    def clear(self) -> None:
        with self._lock:
            self._data.clear()
            self._dest.clear()


#: The process's solution memory (used when PlanOptions.reuse_solutions is set).
MEMORY = SolutionMemory()


def moved_to(problem: Problem, item: Remembered, key: StructureKey, mesh: FloatArray) -> NlpOutcome:
    """The remembered solution with its states moved onto this problem's boundary states: the
    start's change fading out linearly in time, the goal's fading in (multipliers kept)."""
    if item.start == problem.start and item.goal == problem.goal:
        return item.outcome
    d0 = problem.start_array - np.asarray(item.start)
    d1 = problem.goal_array - np.asarray(item.goal)

    def delta(t: FloatArray) -> FloatArray:
        s = np.clip(t / problem.horizon, 0.0, 1.0)[None, :]
        return d0[:, None] * (1 - s) + d1[:, None] * s

    w = transcription(key).shift_states(item.outcome.w, mesh, delta)
    return replace(item.outcome, w=w)


# ---------------------------------------------------------------------------- exact repeats
@dataclass(frozen=True)
class Repeat:
    """The verified plan a problem ended with: its mesh, NLP solution and clearance margins."""

    breaks: FloatArray
    outcome: NlpOutcome
    margins: FloatArray
    guess: str
    swept: tuple[bool, ...] = ()
    #: the obstacles as its NLP had them, when a screening left parts out (else None)
    planned: tuple[Any, ...] | None = None

    @property
    def nbytes(self) -> int:
        o = self.outcome
        return int(self.breaks.nbytes + o.w.nbytes + o.lam_x.nbytes + o.lam_g.nbytes)


def repeat_key(problem: Problem, options: PlanOptions) -> Hashable:
    """Everything that decides a collocation plan: the problem and the search options (not
    the output samples or the time budget, which do not change a plan that finished)."""
    return (
        problem.vehicle,
        scenario_key(problem),
        problem.start,
        problem.goal,
        options.nodes,
        options.scheme,
        options.max_starts,
        options.max_refinements,
        options.dynamics_tolerance,
        options.screening,
    )


class RepeatMemory:
    """Per process, the final verified plan of recent problems (LRU, bounded in bytes)."""

    def __init__(self, max_bytes: int = 64 * 2**20) -> None:
        self._data: OrderedDict[Hashable, Repeat] = OrderedDict()
        self._bytes = 0
        self.max_bytes = max_bytes
        self._lock = threading.Lock()

    @property
    def nbytes(self) -> int:
        return self._bytes

    def get(self, key: Hashable) -> Repeat | None:
        with self._lock:
            item = self._data.get(key)
            if item is not None:
                self._data.move_to_end(key)
            return item

    def put(self, key: Hashable, item: Repeat) -> None:
        with self._lock:
            old = self._data.pop(key, None)
            self._bytes -= 0 if old is None else old.nbytes
            self._data[key] = item
            self._bytes += item.nbytes
            while self._bytes > self.max_bytes and len(self._data) > 1:
                _, dropped = self._data.popitem(last=False)
                self._bytes -= dropped.nbytes

    def clear(self) -> None:
        with self._lock:
            self._data.clear()
            self._bytes = 0


#: The process's exact-repeat memory (PlanOptions.reuse_solutions true).
REPEATS = RepeatMemory()
