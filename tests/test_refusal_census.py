"""scripts/refusal_census.py: it counts the refusals a planner meets, and only those."""

from __future__ import annotations

import numpy as np

from pushwiper.stroke import Stroke


class _OffTheTable:
    """A planner whose every stroke ends 5 cm past the work area's right edge."""

    def plan(self, obs):
        x1 = obs.frame.bounds_m[1]
        xs = np.linspace(0.0, x1 + 0.05, 16)
        return Stroke(np.column_stack((xs, np.zeros(16), np.zeros(16))))


def test_census_counts_refusals_and_the_runs_they_end(load_script, monkeypatch):
    census = load_script("refusal_census").census
    clean = census("po_synth", 1, 2)
    assert clean["runs"] == 4 and 4 <= clean["strokes"] <= 8
    assert clean["refusals"] == clean["runs_refused"] == clean["ended_refused"] == 0

    import pushwiper.planning

    monkeypatch.setattr(pushwiper.planning, "make_planner", lambda name, seed=None: _OffTheTable())
    off = census("po_synth", 1, 2)
    # each run: the stroke refused, replanned, refused again ... the fourth ends it
    assert off == {"runs": 4, "strokes": 0, "refusals": 16, "runs_refused": 4, "ended_refused": 4}
