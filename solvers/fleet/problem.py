"""A fleet's problem: each vehicle's own problem among the shared obstacles, and the pairs'
separations. Nothing here plans."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field

from solvers.model.problem import Problem


@dataclass(frozen=True)
class Fleet:
    """Several vehicles to plan together.

    Attributes
    ----------
    names : the vehicles' names (unique), in the request's order.
    problems : each vehicle's problem (start, goal, horizon, its shared obstacles, limits,
        vehicle, current), in the same order; no vehicle among its obstacles yet.
    separation : the least distance (m) between any two vehicles at every time.
    pair_separation : a pair's own separation (m), keyed by the two names sorted.
    """

    names: tuple[str, ...]
    problems: tuple[Problem, ...]
    separation: float
    pair_separation: Mapping[tuple[str, str], float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if len(self.names) != len(self.problems):
            raise ValueError(
                f"names and problems: expected one length, got {len(self.names)} and "
                f"{len(self.problems)}"
            )

    @property
    def size(self) -> int:
        return len(self.names)

    def required(self, i: int, j: int) -> float:
        """The separation (m) vehicles i and j keep."""
        first, second = sorted((self.names[i], self.names[j]))
        return float(self.pair_separation.get((first, second), self.separation))

    def pairs(self) -> Iterator[tuple[int, int]]:
        """Every pair (i, j), i < j, in order."""
        for j in range(self.size):
            for i in range(j):
                yield i, j
