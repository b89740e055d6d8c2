"""The floor grid a plan is evaluated on: square cells over the building at the tag height.

Cell (i, j) has its centre at (x₀ + (j + ½)·c, y₀ + (i + ½)·c) [m] with c the cell size and
(x₀, y₀) the lower-left corner of the building's bounds (wall centre lines); rows run along y,
columns along x, so a map ``m[i, j]`` is drawn with ``origin="lower"``. A cell is *free* when its
centre lies outside every wall and obstacle footprint (a forklift cannot stand inside a rack):
in a prism's frame (centre c, unit axes u, v, half-extents a, b) the point p is inside when
|(p − c)·u| ≤ a and |(p − c)·v| ≤ b. Maps hold NaN on cells that are not free.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ForktrackError
from ..scene import Scene

MAX_CELLS = 4_000_000  #: refuse grids beyond this many cells (memory of the (N, M) link arrays)


@dataclass(frozen=True)
class FloorGrid:
    """Cell centres of the floor: ``x_m`` (nx,), ``y_m`` (ny,) [m], ``free`` (ny, nx) bool."""

    cell_m: float
    x_m: np.ndarray
    y_m: np.ndarray
    free: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return self.free.shape  # type: ignore[return-value]

    @property
    def n_free(self) -> int:
        return int(np.count_nonzero(self.free))

    @property
    def free_area_m2(self) -> float:
        return self.n_free * self.cell_m**2

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) [m] of the cell edges (matplotlib's imshow extent)."""
        h = self.cell_m / 2
        return (
            float(self.x_m[0] - h),
            float(self.x_m[-1] + h),
            float(self.y_m[0] - h),
            float(self.y_m[-1] + h),
        )

    def free_xy(self) -> np.ndarray:
        """(N, 2) centres of the free cells [m], row-major (the order of :meth:`to_map`)."""
        xx, yy = np.meshgrid(self.x_m, self.y_m)
        return np.column_stack([xx[self.free], yy[self.free]])

    def to_map(self, values: np.ndarray) -> np.ndarray:
        """(ny, nx) float map with ``values`` (N,) on the free cells and NaN elsewhere."""
        out = np.full(self.shape, np.nan)
        out[self.free] = values
        return out


def check_cell(cell_m: float, option: str = "--cell") -> float:
    """A cell size [m] that is finite and > 0 (ForktrackError otherwise)."""
    if not (isinstance(cell_m, int | float) and math.isfinite(cell_m) and cell_m > 0):
        raise ForktrackError(f"cell size must be a finite number > 0 m, got {cell_m!r}", field=option)
    return float(cell_m)


def inside_any_prism(scene: Scene, xy: np.ndarray) -> np.ndarray:
    """(N,) True where the 2-D point lies inside (or on) a wall or obstacle footprint."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    inside = np.zeros(xy.shape[0], dtype=bool)
    for k in range(scene.n_prisms):
        rel = xy - scene.centre[k]
        s = rel @ scene.axis_u[k]
        r = rel @ scene.axis_v[k]
        inside |= (np.abs(s) <= scene.half[k, 0]) & (np.abs(r) <= scene.half[k, 1])
    return inside


def floor_grid(scene: Scene, bounds: tuple[float, float, float, float], cell_m: float) -> FloorGrid:
    """Cells of size ``cell_m`` [m] covering ``bounds`` (xmin, ymin, xmax, ymax) [m]."""
    cell_m = check_cell(cell_m)
    xmin, ymin, xmax, ymax = bounds
    nx = max(1, math.floor((xmax - xmin) / cell_m + 1e-9))
    ny = max(1, math.floor((ymax - ymin) / cell_m + 1e-9))
    if nx * ny > MAX_CELLS:
        raise ForktrackError(
            f"{nx} x {ny} = {nx * ny} cells exceed the limit of {MAX_CELLS}; use a larger cell",
            field="--cell",
        )
    x0 = xmin + 0.5 * ((xmax - xmin) - nx * cell_m)  # centre the grid when the size is not a multiple
    y0 = ymin + 0.5 * ((ymax - ymin) - ny * cell_m)
    x = x0 + (np.arange(nx) + 0.5) * cell_m
    y = y0 + (np.arange(ny) + 0.5) * cell_m
    xx, yy = np.meshgrid(x, y)
    free = ~inside_any_prism(scene, np.column_stack([xx.ravel(), yy.ravel()])).reshape(ny, nx)
    return FloorGrid(cell_m=cell_m, x_m=x, y_m=y, free=free)
