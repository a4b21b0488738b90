"""The paper's numbers, kept once (``pushwiper.paper``), and the one source of the version.

Truth for the tables is the paper's own arithmetic: an "avg" cell is the mean of the
cells it averages (equal trial counts, to the table's rounding) and Table IV's printed
gains are the ratios of its two rows.  The library defaults that follow the paper must
read the same numbers.
"""

from __future__ import annotations

import tomllib
from importlib.metadata import version
from pathlib import Path

import pytest

import pushwiper
from pushwiper import paper
from pushwiper._version import UNKNOWN_VERSION, source_tree_version

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("method", ["fc", "po", "push_wiper"])
def test_table_i_averages_are_means_of_their_cells(method):
    t = paper.TABLE_I_MAIN
    for material in ("ketchup", "peanut_butter"):
        cells = [t[(method, material, lay)][0] for lay in ("simple", "complex")]
        assert t[(method, material, "avg")][0] == pytest.approx(sum(cells) / 2, abs=0.02)
    both = [t[(method, m, "avg")][0] for m in ("ketchup", "peanut_butter")]
    # PO's overall mean (44.98) is 0.035 off the mean of its two averages (45.015)
    assert t[(method, "overall", "avg")][0] == pytest.approx(sum(both) / 2, abs=0.05)


def test_table_ii_averages_are_means_of_their_cells():
    t = paper.TABLE_II_CURVED
    for surface in ("convex", "concave"):
        both = [t[(surface, m)][0] for m in ("ketchup", "peanut_butter")]
        assert t[(surface, "avg")][0] == pytest.approx(sum(both) / 2, abs=0.01)


def test_table_iv_gains_are_the_printed_percentages():
    printed = {"ketchup": 6.66, "peanut_butter": 15.73, "avg": 10.97}  # Table IV superscripts
    for key, gain in printed.items():
        without, with_post = paper.TABLE_IV_POST[key]
        assert 100 * (with_post / without - 1) == pytest.approx(gain, abs=0.01)


def test_library_defaults_read_the_papers_numbers():
    from pushwiper import stop_rule
    from pushwiper.control import ControllerConfig
    from pushwiper.curved_eval import PAPER_CURVED
    from pushwiper.evaluation import PAPER, EvalConfig, run_episode
    from pushwiper.mask import SIMPLE_AREA_FRACTION
    from pushwiper.sim.materials import ETA_PEANUT_BUTTER
    from pushwiper.stroke import N_ACTIONS, SPONGE

    assert PAPER is paper.PAPER and PAPER_CURVED is paper.TABLE_II_CURVED
    assert stop_rule.Q_TH_PX == EvalConfig().q_th_px == paper.Q_TH_PX == 100
    assert run_episode.__kwdefaults__["horizon_s"] == paper.RUNTIME_S
    cc = ControllerConfig()
    assert (cc.force_setpoint_n, cc.rate_hz) == (paper.FORCE_SETPOINT_N, paper.CONTROL_RATE_HZ)
    assert (SPONGE.length_m, SPONGE.width_m) == (paper.SPONGE_LENGTH_M, paper.SPONGE_WIDTH_M)
    assert N_ACTIONS == paper.N_ACTIONS == 16
    assert SIMPLE_AREA_FRACTION == paper.SIMPLE_AREA_FRACTION
    assert ETA_PEANUT_BUTTER == paper.VISCOSITY_PEANUT_BUTTER_PA_S


def test_version_has_one_source():
    declared = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert pushwiper.__version__ == version("pushwiper") == declared
    assert source_tree_version(ROOT / "pyproject.toml") == declared
    assert source_tree_version(ROOT / "no-such-pyproject.toml") == UNKNOWN_VERSION
    text = (ROOT / "pushwiper" / "__init__.py").read_text()
    assert declared not in text  # no second copy in the package


def test_stop_rule_quotes_cite_the_papers_sections():
    """The area rule ("below 100 pixels") is the paper's IV-B (Implementation), the
    solids rule ("connected regions is one") its IV-E (unseen objects and stains)."""
    import re

    from pushwiper import stop_rule

    text = (ROOT / "pushwiper" / "stop_rule.py").read_text()
    assert "IV-D" not in text and "Sec. III" not in text
    assert re.search(r"below 100 pixels\" \(paper,\s+Sec\. IV-B\)", stop_rule.__doc__)
    assert '(Sec. IV-E: "if the final number of connected' in stop_rule.__doc__
    assert "paper Sec. IV-E" in stop_rule.solid_score.__doc__
