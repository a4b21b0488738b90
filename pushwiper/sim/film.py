"""The film grid: thin material on the surface, as volume per cell [m^3].

Pure numpy helpers over a (rows, cols) float array ``film`` whose cell (i, j) covers
``x in [x0 + j dx, x0 + (j + 1) dx)``, ``y in [y0 + i dy, y0 + (i + 1) dy)`` of the
capture plane.  Every function moves volume between the film and a caller's
bookkeeping and returns the exact amount it moved, so the mass ledger stays closed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FilmGrid:
    """Geometry of the film grid: shape (rows, cols), origin (x0, y0) [m], cell (dx, dy) [m]."""

    shape: tuple[int, int]
    x0: float
    y0: float
    dx: float
    dy: float

    @property
    def cell_area_m2(self) -> float:
        return self.dx * self.dy

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """(cols,) x and (rows,) y cell centres [m]."""
        return (
            self.x0 + (np.arange(self.shape[1]) + 0.5) * self.dx,
            self.y0 + (np.arange(self.shape[0]) + 0.5) * self.dy,
        )

    def cell_of(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) int indices of the cells holding points (N, 2) [m] (clipped to the grid)."""
        # (np.clip's wrapper costs more than the work for the few points of a tick)
        c = ((xy[:, 0] - self.x0) / self.dx).astype(np.int64)
        r = ((xy[:, 1] - self.y0) / self.dy).astype(np.int64)
        np.minimum(np.maximum(c, 0, out=c), self.shape[1] - 1, out=c)
        np.minimum(np.maximum(r, 0, out=r), self.shape[0] - 1, out=r)
        return r, c


_OFFSETS: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _offsets(k: int) -> tuple[np.ndarray, np.ndarray]:
    if k not in _OFFSETS:
        off = np.arange(-k, k + 1)
        orr, occ = np.meshgrid(off, off, indexing="ij")
        _OFFSETS[k] = (orr.ravel(), occ.ravel())
    return _OFFSETS[k]


def deposit(
    film: np.ndarray, grid: FilmGrid, xy: np.ndarray, volume: np.ndarray, radius_m: np.ndarray
) -> float:
    """Spread ``volume[k]`` [m^3] evenly over the square of cells within ``radius_m[k]`` of ``xy[k]``.

    Squares are clipped to the grid (nothing leaves the work area: a clipped square puts
    its whole volume on the cells that remain).  Returns the total volume added.
    """
    if volume.size == 0:
        return 0.0
    rows_n, cols_n = grid.shape
    r0, c0 = grid.cell_of(xy)
    half = np.maximum(0, np.round(radius_m / min(grid.dx, grid.dy) - 0.5)).astype(np.int64)
    flat_all, w_all = [], []
    for k in np.unique(half).tolist():
        sel = np.nonzero(half == k)[0] if half.size > 1 else np.zeros(1, np.int64)
        orr, occ = _offsets(k)
        rs, cs = r0[sel], c0[sel]
        # squares inside the grid (most): flat index r * cols + c, all (2k + 1)^2 cells
        flat = (rs * cols_n + cs)[:, None] + (orr * cols_n + occ)[None, :]
        w = np.repeat(volume[sel] / orr.size, orr.size).reshape(flat.shape)
        edge = np.nonzero((rs < k) | (rs >= rows_n - k) | (cs < k) | (cs >= cols_n - k))[0]
        if edge.size:  # clipped squares: the cells left share the volume, the rest get 0
            rr = rs[edge, None] + orr[None, :]
            cc = cs[edge, None] + occ[None, :]
            inside = (rr >= 0) & (rr < rows_n) & (cc >= 0) & (cc < cols_n)
            n_in = inside.sum(axis=1)
            w[edge] = np.where(inside, (volume[sel[edge]] / n_in)[:, None], 0.0)
            flat[edge] = np.minimum(np.maximum(rr, 0), rows_n - 1) * cols_n + np.minimum(
                np.maximum(cc, 0), cols_n - 1
            )
        flat_all.append(flat.ravel())
        w_all.append(w.ravel())
    flat = flat_all[0] if len(flat_all) == 1 else np.concatenate(flat_all)
    ws = w_all[0] if len(w_all) == 1 else np.concatenate(w_all)
    np.add.at(film.reshape(-1), flat, ws)
    return float(volume.sum())


@dataclass(frozen=True)
class FaceCells:
    """Film cells under the sponge face at one pose.

    ``rows``, ``cols``: indices; ``along``: coordinate of each cell centre along the
    direction of travel [m] from the sponge centre (None if the sponge is not moving);
    ``extent``/``extent_perp``: half the face's extent along / across that direction [m].
    """

    rows: np.ndarray
    cols: np.ndarray
    along: np.ndarray | None
    extent: float
    extent_perp: float = 0.0


def face_cells(
    grid: FilmGrid,
    xc: np.ndarray,
    yc: np.ndarray,
    centre: tuple[float, float],
    yaw: float,
    half_l: float,
    half_w: float,
    direction: np.ndarray | None,
) -> FaceCells:
    """Cells whose centre lies under the sponge face (centre [m], yaw [rad], half sizes [m]).

    ``xc``/``yc`` are the cell-centre coordinates of ``grid`` (:meth:`FilmGrid.centres`).
    """
    import cv2

    rad = float(np.hypot(half_l, half_w))
    c0 = max(0, int((centre[0] - rad - grid.x0) / grid.dx))
    c1 = min(grid.shape[1], int((centre[0] + rad - grid.x0) / grid.dx) + 2)
    r0 = max(0, int((centre[1] - rad - grid.y0) / grid.dy))
    r1 = min(grid.shape[0], int((centre[1] + rad - grid.y0) / grid.dy) + 2)
    if c0 >= c1 or r0 >= r1:
        e = np.zeros(0, np.int64)
        return FaceCells(e, e, None, 0.0, 0.0)
    cs, sn = np.cos(yaw), np.sin(yaw)
    local = np.array([[-half_l, -half_w], [half_l, -half_w], [half_l, half_w], [-half_l, half_w]])
    corners = local @ np.array([[cs, sn], [-sn, cs]]) + np.asarray(centre)
    # corners in window cell-index coordinates (cell centre (i, j) at integer (j, i))
    u = (corners[:, 0] - grid.x0) / grid.dx - 0.5 - c0
    v = (corners[:, 1] - grid.y0) / grid.dy - 0.5 - r0
    win = np.zeros((r1 - r0, c1 - c0), np.uint8)
    shift = 8
    pts = np.round(np.column_stack((u, v)) * (1 << shift)).astype(np.int32)
    cv2.fillConvexPoly(win, pts, 1, cv2.LINE_8, shift)
    rr, cc = np.nonzero(win.view(bool))  # (0/1 bytes; numpy's bool nonzero is faster)
    along = None
    extent = extent_perp = 0.0
    if direction is not None:
        along = (xc[cc + c0] - centre[0]) * direction[0] + (yc[rr + r0] - centre[1]) * direction[1]
        ux, uy = direction[0] * cs + direction[1] * sn, -direction[0] * sn + direction[1] * cs
        extent = half_l * abs(ux) + half_w * abs(uy)
        extent_perp = half_l * abs(uy) + half_w * abs(ux)
    return FaceCells(rr + r0, cc + c0, along, extent, extent_perp)
