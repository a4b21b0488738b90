"""``executor.concatenate_reports``: the one rule both the Pinocchio and the UR7e
executors join a primitive's piece reports by (they had a copy each, which disagreed on
times, messages and extras)."""

from __future__ import annotations

import numpy as np
import pytest

from pushwiper.executor import PIECE_GAP_S, ExecutionReport, concatenate_reports


def _piece(t: np.ndarray, duration: float, *, fault=None, message="", extra=None):
    n = len(t)
    return ExecutionReport(
        times=t,
        achieved_positions=np.full((n, 3), float(n)),
        commanded_positions=np.zeros((n, 3)),
        force_z_n=np.arange(n, dtype=float),
        tracking_error_m=np.zeros(n),
        force_error_n=np.zeros(n),
        duration_s=duration,
        fault=fault,
        message=message,
        extra=extra if extra is not None else {},
    )


def test_cycle_clock_pieces_continue_by_their_duration():
    """Pinocchio's pieces: samples at k dt from 0, duration = last + dt; the next piece
    starts one cycle after the last sample, as one uninterrupted loop would."""
    dt = 0.01
    a = _piece(np.arange(5) * dt, 5 * dt, extra={"phase": ["TRACK"] * 5, "q": np.ones((5, 6))})
    b = _piece(np.arange(3) * dt, 3 * dt, extra={"phase": ["RETRACT"] * 3, "q": np.zeros((3, 6))})
    r = concatenate_reports([a, b])
    np.testing.assert_allclose(r.times, np.arange(8) * dt, atol=1e-12)
    assert r.duration_s == pytest.approx(8 * dt)
    assert r.extra["phase"] == ["TRACK"] * 5 + ["RETRACT"] * 3
    assert r.extra["q"].shape == (8, 6) and r.extra["pieces"] == 2
    np.testing.assert_array_equal(r.force_z_n, [0, 1, 2, 3, 4, 0, 1, 2])
    assert r.fault is None and r.message == ""


def test_pieces_whose_duration_ends_at_the_last_sample_keep_a_gap():
    """UR7e's pieces: the duration is the last sample's time, so the next piece starts
    PIECE_GAP_S after it (the times stay strictly increasing); a piece timed from a
    clock that does not start at 0 is shifted to start at its place."""
    a = _piece(np.array([0.0, 0.5, 1.0]), 1.0)
    b = _piece(np.array([10.0, 10.5]), 0.5, fault="over_force", message="contact force 70 N")
    c = _piece(np.array([0.0, 0.2]), 0.2, fault="nan_input", message="NaN")
    r = concatenate_reports([a, b, c])
    gap = PIECE_GAP_S
    np.testing.assert_allclose(
        r.times, [0.0, 0.5, 1.0, 1.0 + gap, 1.5 + gap, 1.5 + 2 * gap, 1.7 + 2 * gap]
    )
    assert np.all(np.diff(r.times) > 0)
    assert r.fault == "over_force"  # the first fault wins
    assert r.message == "contact force 70 N; NaN"
    assert r.duration_s == pytest.approx(1.7)


def test_an_extra_missing_from_a_piece_is_not_joined_and_one_piece_is_itself():
    a = _piece(np.arange(2) * 0.1, 0.2, extra={"phase": ["A", "A"]})
    b = _piece(np.arange(2) * 0.1, 0.2, extra={"phase": ["B", "B"], "note": "last"})
    r = concatenate_reports([a, b])
    assert r.extra["phase"] == ["A", "A", "B", "B"] and r.extra["note"] == "last"
    c = _piece(np.arange(2) * 0.1, 0.2, extra={"phase": ["C"]})  # not one a sample
    assert concatenate_reports([a, c]).extra["phase"] == ["C"]
    assert concatenate_reports([a]) is a
