"""Film-grid geometry: deposits conserve volume, face cells match the sponge face."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from pushwiper.sim.film import FilmGrid, deposit, face_cells

GRID = FilmGrid((240, 320), -0.25, -0.2, 0.5 / 320, 0.4 / 240)
XC, YC = GRID.centres()


@given(
    st.lists(
        st.tuples(
            st.floats(-0.3, 0.3), st.floats(-0.25, 0.25), st.floats(0, 1e-6), st.floats(0, 0.03)
        ),
        min_size=1,
        max_size=20,
    )
)
def test_deposit_conserves_volume_even_at_the_border(items):
    film = np.zeros(GRID.shape)
    arr = np.array(items)
    added = deposit(film, GRID, arr[:, :2], arr[:, 2], arr[:, 3])
    assert added == float(arr[:, 2].sum())
    assert math.isclose(film.sum(), added, rel_tol=1e-12, abs_tol=1e-18)
    assert film.min() >= 0.0


def test_deposit_spreads_over_the_radius():
    film = np.zeros(GRID.shape)
    deposit(film, GRID, np.array([[0.0, 0.0]]), np.array([1.0]), np.array([0.01]))
    rows, cols = np.nonzero(film)
    # a square of side ~2 r = 2 cm: 13 x 13 cells of 1.56 x 1.67 mm
    assert 11 <= np.ptp(rows) + 1 <= 14 and 11 <= np.ptp(cols) + 1 <= 14
    assert np.allclose(film[rows, cols], 1.0 / rows.size)


@given(st.floats(-0.15, 0.15), st.floats(-0.1, 0.1), st.floats(-math.pi, math.pi))
def test_face_cells_cover_the_sponge_face(x, y, yaw):
    fc = face_cells(
        GRID, XC, YC, (x, y), yaw, 0.055, 0.035, np.array([math.cos(yaw), math.sin(yaw)])
    )
    n = fc.rows.size
    expected = 0.11 * 0.07 / (GRID.dx * GRID.dy)
    perimeter_cells = 2 * (0.11 + 0.07) / min(GRID.dx, GRID.dy)
    assert abs(n - expected) <= perimeter_cells  # boundary cells only
    flat = fc.rows * GRID.shape[1] + fc.cols
    assert np.unique(flat).size == n  # distinct cells
    # every cell centre lies (up to one cell) inside the face in the sponge frame
    dx, dy = XC[fc.cols] - x, YC[fc.rows] - y
    lx = dx * math.cos(yaw) + dy * math.sin(yaw)
    ly = -dx * math.sin(yaw) + dy * math.cos(yaw)
    tol = math.hypot(GRID.dx, GRID.dy)
    assert np.all(np.abs(lx) <= 0.055 + tol) and np.all(np.abs(ly) <= 0.035 + tol)
    assert np.all(np.abs(fc.along) <= fc.extent + tol)
