"""A plan's current: components (a formula in t, x, y), a forecast dataset uploaded to POST
/currents, or a small field given inline as arrays; and the answers of the /currents resource.

* ``{"dataset": id, "depth": 5.0, "start_time": "2026-12-23T06:00:00Z"}``: the layer at that
  depth (m, positive down; between two levels, their linear interpolation), the plan's t = 0
  at that instant (default: the forecast's first time). Land in the forecast is kept out of,
  ``land_clearance`` (m) from its cells.
* ``{"grid": {"x": [...], "y": [...], "t": [...], "vx": ..., "vy": ...}}``: axes in the local
  frame (x north, y east, m; t in s from the plan's start, optional), values nested
  ``[x][y]`` (steady) or ``[t][x][y]`` (m/s).

Either becomes a :class:`solvers.model.gridded.GriddedCurrent` (the one spline every stage
evaluates).
"""

from __future__ import annotations

from typing import Annotated, Any

import numpy as np
from pydantic import AwareDatetime, Discriminator, Field, Tag, field_validator, model_validator

from schemas.base import StrictModel
from solvers.model.current import compile_current
from solvers.model.gridded import Grid, check_grid

#: The first character of a union's tags (as schemas.plan's UNION_TAG; left out of errors).
UNION_TAG = "~"
Finite = Annotated[float, Field(allow_inf_nan=False, strict=True)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False, strict=True)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False, strict=True)]

#: Most nodes per axis of an inline grid, and most values of one.
MAX_INLINE_AXIS = 200
MAX_INLINE_VALUES = 200_000
DATASET_ID = r"^[0-9a-f]{32}$"

Axis = Annotated[list[Finite], Field(min_length=1, max_length=MAX_INLINE_AXIS)]
Values = list[list[Finite]] | list[list[list[Finite]]]


class DatasetCurrent(StrictModel):
    """The current of an uploaded forecast (POST /currents)."""

    dataset: Annotated[str, Field(pattern=DATASET_ID)] = Field(description="the dataset's id")
    depth: NonNegative | None = Field(
        default=None, description="m, positive down; needed when the file has several levels"
    )
    start_time: AwareDatetime | None = Field(
        default=None,
        description="the forecast's instant that is the plan's t = 0 (default: its first time)",
    )
    land_clearance: Positive = Field(
        default=1.0, description="distance the vehicle keeps from the forecast's land cells (m)"
    )

    def instant(self) -> np.datetime64 | None:
        """start_time as a UTC datetime64[ns] (None when not given)."""
        if self.start_time is None:
            return None
        utc = self.start_time.timestamp()
        return np.datetime64(round(utc * 1e9), "ns")


class GridValues(StrictModel):
    """A field on a local grid: axes strictly increasing, values [x][y] or [t][x][y]."""

    x: Axis = Field(description="north (m), at least 4 values")
    y: Axis = Field(description="east (m), at least 4 values")
    t: Axis | None = Field(default=None, description="s from the plan's start; absent: steady")
    vx: Values = Field(description="north component (m/s)")
    vy: Values = Field(description="east component (m/s)")

    @model_validator(mode="after")
    def _makes_a_field(self) -> GridValues:
        self.grid()  # raises CurrentError (a ValueError) naming the axis or array
        return self

    def grid(self) -> Grid:
        """The samples as a :class:`Grid` (vx, vy as (nx, ny, nt))."""
        t = np.asarray(self.t if self.t is not None else [0.0], dtype=float)
        arrays = []
        for name in ("vx", "vy"):
            raw = getattr(self, name)
            try:
                a = np.asarray(raw, dtype=float)
            except ValueError:
                raise ValueError(f"{name}: a ragged array (rows of different lengths)") from None
            if a.size > MAX_INLINE_VALUES:
                raise ValueError(f"{name}: {a.size} values; at most {MAX_INLINE_VALUES}")
            want = 2 if self.t is None else 3
            if a.ndim != want:
                raise ValueError(
                    f"{name}: expected {want} nested levels ("
                    + ("[x][y]" if want == 2 else "[t][x][y]")
                    + f"), got {a.ndim}"
                )
            arrays.append(a[:, :, None] if a.ndim == 2 else np.moveaxis(a, 0, -1))
        grid = Grid(np.asarray(self.x, float), np.asarray(self.y, float), t, *arrays)
        check_grid(grid)
        return grid


class GridCurrent(StrictModel):
    """A small field given inline."""

    grid: GridValues


class DatasetOut(StrictModel):
    """A stored forecast: its id, when it came, its size and what the reader found in it."""

    id: str
    created_at: str
    filename: str | None = None
    bytes: int
    summary: dict[str, Any] = Field(
        description="variables, grid (kind, shape, spacing), time span, depth levels, bbox, "
        "land and water cells per level, the largest speed and where"
    )


def current_form(value: Any) -> str:
    """Which form a current is given in: a dataset, a grid, or components (a formula)."""
    if isinstance(value, dict):
        if "dataset" in value:
            return f"{UNION_TAG}dataset"
        if "grid" in value:
            return f"{UNION_TAG}grid"
    if isinstance(value, DatasetCurrent):
        return f"{UNION_TAG}dataset"
    if isinstance(value, GridCurrent):
        return f"{UNION_TAG}grid"
    return f"{UNION_TAG}formula"


class Current(StrictModel):
    """The water's velocity in the earth frame (m/s): each component a number or an
    expression in t (s) and the vehicle's position x, y (m), e.g. "0.3 + 0.02*y"."""

    x: str | Finite = Field(default=0.0, description="Vx (m/s): a number or text in t, x, y")
    y: str | Finite = Field(default=0.0, description="Vy (m/s): a number or text in t, x, y")

    @field_validator("x", "y")
    @classmethod
    def _field_compiles(cls, value: str | float) -> str | float:
        compile_current(value, 0.0)  # raises CurrentError (a ValueError) naming what and where
        return value


#: A plan's current: components (a formula), a forecast dataset or an inline grid
#: (:mod:`schemas.forecast`); each judged against the one form it was meant as.
AnyCurrent = Annotated[
    Annotated[Current, Tag(f"{UNION_TAG}formula")]
    | Annotated[DatasetCurrent, Tag(f"{UNION_TAG}dataset")]
    | Annotated[GridCurrent, Tag(f"{UNION_TAG}grid")],
    Discriminator(current_form),
]
