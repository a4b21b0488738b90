"""Material parameter sets and the frozen file."""

from __future__ import annotations

import json

import pytest

from pushwiper import paper
from pushwiper.errors import InvalidInputError, UnknownNameError
from pushwiper.sim import MATERIALS, SimConfig, get_material
from pushwiper.sim.materials import (
    ETA_KETCHUP,
    ETA_PEANUT_BUTTER,
    MATERIALS_JSON,
    TRAINING_MATERIALS,
    Material,
    physical_defaults,
)


def test_all_materials_present_and_tagged():
    assert set(MATERIALS) == {
        "ketchup",
        "peanut_butter",
        "liquid",
        "solid",
        "pepper_sauce",
        "oyster_sauce",
    }
    unseen = {n for n, m in MATERIALS.items() if m.unseen}
    assert unseen == {"pepper_sauce", "oyster_sauce"}
    assert set(TRAINING_MATERIALS) & unseen == set()


def test_training_viscosities_follow_the_paper():
    k, pb = MATERIALS["ketchup"], MATERIALS["peanut_butter"]
    lo, hi = paper.VISCOSITY_KETCHUP_PA_S
    assert k.viscosity_pa_s == ETA_KETCHUP and lo <= k.viscosity_pa_s <= hi
    assert pb.viscosity_pa_s == ETA_PEANUT_BUTTER == paper.VISCOSITY_PEANUT_BUTTER_PA_S
    assert 15 <= pb.viscosity_pa_s / k.viscosity_pa_s <= 30  # ~1:20


def test_parameters_are_ordered_by_adhesion():
    """The physical laws order adhesion by viscosity.  (The FC fit rescales ketchup's and
    peanut butter's film laws independently; with pores that take ketchup up readily the
    fitted ketchup film is the thicker one: docs/sim.md, "Calibration".)"""
    phys = {n: m for n, (m, _) in physical_defaults().items()}
    k, pb, liq, sol = (phys[n] for n in ("ketchup", "peanut_butter", "liquid", "solid"))
    assert pb.film_deposit_m > k.film_deposit_m > liq.film_deposit_m > sol.film_deposit_m == 0
    assert pb.smear_film_m > k.smear_film_m > liq.smear_film_m > sol.smear_film_m == 0
    k, pb, liq, sol = (MATERIALS[n] for n in ("ketchup", "peanut_butter", "liquid", "solid"))
    assert min(pb.film_deposit_m, k.film_deposit_m) > liq.film_deposit_m > sol.film_deposit_m
    assert pb.yield_stress_pa > k.yield_stress_pa > liq.yield_stress_pa == 0.0
    assert sol.rigid and not sol.coalesce and sol.pickup_fraction == 0


def test_unseen_sauces_differ_from_training_and_span_the_range():
    eta = sorted(MATERIALS[n].viscosity_pa_s for n in ("pepper_sauce", "oyster_sauce"))
    assert eta[0] < ETA_KETCHUP < eta[1] < ETA_PEANUT_BUTTER  # one beyond, one between
    for n in ("pepper_sauce", "oyster_sauce"):
        m = MATERIALS[n]
        for t in TRAINING_MATERIALS:
            assert m.film_deposit_m != MATERIALS[t].film_deposit_m


def test_frozen_file_has_a_rationale_for_every_parameter():
    doc = json.loads(MATERIALS_JSON.read_text())
    assert doc["format"] == 1
    for name in TRAINING_MATERIALS:
        entry = doc["materials"][name]
        for key in (
            "film_deposit_m",
            "smear_film_m",
            "yield_stress_pa",
            "density_kg_m3",
            "pickup_fraction",
            "edge_hold_m2",
            "spill_fraction",
            "viscosity_pa_s",
        ):
            assert key in entry["rationale"] and entry["rationale"][key]
    assert "calibration" in doc


def test_physical_defaults_keep_non_training_materials_frozen():
    """Liquids, solids and the unseen sauces are never fitted: the file equals the physics."""
    phys = physical_defaults()
    for name in ("liquid", "solid", "pepper_sauce", "oyster_sauce"):
        assert MATERIALS[name] == phys[name][0]


def test_validation_names_the_field():
    good = MATERIALS["ketchup"]
    with pytest.raises(InvalidInputError, match=r"ketchup\.pickup_fraction"):
        good.replace(pickup_fraction=1.5)
    with pytest.raises(InvalidInputError, match="film_deposit_m"):
        good.replace(film_deposit_m=float("nan"))
    with pytest.raises(InvalidInputError, match="rigid"):
        MATERIALS["solid"].replace(coalesce=True)
    with pytest.raises(InvalidInputError, match="unknown material parameter"):
        good.replace(stickiness=1.0)
    with pytest.raises(UnknownNameError, match="known: "):
        get_material("mayonnaise")
    assert isinstance(get_material(good), Material)


def test_config_validation_messages():
    with pytest.raises(InvalidInputError, match="collision_slop_m"):
        SimConfig(collision_slop_m=0.1)
    with pytest.raises(InvalidInputError, match="film_cell_px"):
        SimConfig(film_cell_px=7)
    with pytest.raises(InvalidInputError, match="physics_dt_s"):
        SimConfig(physics_dt_s=0.2)
    with pytest.raises(InvalidInputError, match="image_shape"):
        SimConfig(image_shape=(4, 4))
    assert SimConfig().frame.image_shape == (480, 640)
