"""Stain materials: one frozen parameter set per material, with its physical meaning.

The frozen values live in ``materials.json`` beside this module (written by
``scripts/calibrate_materials.py``, with the rationale of every parameter and the fit
residual).  :func:`physical_defaults` holds the physically argued starting values the
calibration starts from; liquids, solids and the unseen sauces keep them.

Viscous materials share one set of scaling laws in the apparent viscosity ``eta``
(Pa s at a shear rate of 10 1/s), relative to ketchup (``ETA_KETCHUP`` = 1.25 Pa s,
Kumbar 2019: 1.0-1.5 Pa s; peanut butter 29.45 Pa s, Citerne 2001, a ratio of ~1:24):
thicker material leaves a thicker film, is picked up more slowly and sticks to the
sponge more (more smear).  How much paste enters the sponge's pores and how much rides
on its faces when it lifts is not a scaling law but the contact physics of
:mod:`pushwiper.sim.contact`, from each material's yield stress, viscosity and density
and the sponge's pores (:class:`pushwiper.sim.SimConfig`).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import asdict, dataclass, fields
from functools import lru_cache
from pathlib import Path

from pushwiper import paper
from pushwiper.errors import InvalidInputError, InvalidTypeError, UnknownNameError

#: Apparent viscosity of ketchup [Pa s] at 10 1/s: the middle of the paper's range
#: (Kumbar et al. 2019: 1.0-1.5 Pa s; :data:`pushwiper.paper.VISCOSITY_KETCHUP_PA_S`).
ETA_KETCHUP = sum(paper.VISCOSITY_KETCHUP_PA_S) / 2.0
#: Apparent viscosity of peanut butter [Pa s] at 10 1/s (Citerne et al. 2001, as quoted).
ETA_PEANUT_BUTTER = paper.VISCOSITY_PEANUT_BUTTER_PA_S
#: The frozen parameter file.
MATERIALS_JSON = Path(__file__).with_name("materials.json")
#: Materials used to train / calibrate (the unseen ones must never be used for either).
TRAINING_MATERIALS = ("ketchup", "peanut_butter")


@dataclass(frozen=True)
class Material:
    """Physical parameters of one stain material (SI units).

    Attributes:
        name: material key.
        viscosity_pa_s: apparent viscosity at 10 1/s [Pa s] (documentation and ordering).
        layer_thickness_m: thickness of a freshly laid stain [m]; blob volume = patch
            area x this.
        density_kg_m3: density [kg/m^3] (pymunk body mass).
        film_deposit_m: film thickness [m] a blob leaves on the surface it is dragged over
            (trail volume = this x blob width x distance).  Adhesion; 0 for solids.
        yield_stress_pa: yield stress tau_y [Pa] (0: Newtonian).  Sets the layer a
            vertical sponge face carries off at lift-off, ``tau_y / (rho g)``, and how
            deep the pressed face pushes the paste into its pores,
            ``P r_p / (2 tau_y)`` (:mod:`pushwiper.sim.contact`).
        pickup_fraction: fraction of the film under the face the sponge absorbs per
            sponge width of travel (capacity permitting), in [0, 1].
        smear_film_m: film thickness [m] a fully loaded sponge re-deposits behind its
            trailing edge over the area it sweeps (scaled by load / capacity): the
            secondary contamination of wiping.
        edge_hold_m2: cross-section of the bank the leading edge can push per metre of
            edge [m^2]; a larger bow wave spills under/around the sponge.
        spill_fraction: fraction of the bow-wave excess that spills per sponge width of
            travel, in [0, 1].
        spread_rate_per_s: fraction of a resting blob's volume that spreads into film per
            second [1/s] (liquids; 0 for pastes).
        friction: Coulomb friction coefficient of the pymunk shapes (blob-blob, blob-sponge).
        scrape_efficiency: fraction of the sponge load one scrape removes, in [0, 1].
        rigid: solid pieces: rigid bodies, no film, no coalescence, no pick-up.
        coalesce: blobs compressed together in front of the sponge merge into one pile.
        unseen: held out: never used for training or calibration.
        color_rgb: render colour (0-255).
    """

    name: str
    viscosity_pa_s: float
    layer_thickness_m: float
    density_kg_m3: float
    film_deposit_m: float
    yield_stress_pa: float
    pickup_fraction: float
    smear_film_m: float
    edge_hold_m2: float
    spill_fraction: float
    spread_rate_per_s: float = 0.0
    friction: float = 0.4
    scrape_efficiency: float = 1.0
    rigid: bool = False
    coalesce: bool = True
    unseen: bool = False
    color_rgb: tuple[int, int, int] = (180, 30, 20)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise InvalidTypeError(f"name must be a non-empty str, got {self.name!r}")
        for f in fields(self):
            v = getattr(self, f.name)
            if f.type in ("float",):
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise InvalidInputError(
                        f"{self.name}.{f.name} must be a finite number, got {v!r}"
                    )
                if v < 0:
                    raise InvalidInputError(f"{self.name}.{f.name} must be >= 0, got {v}")
                object.__setattr__(self, f.name, float(v))
            elif f.type == "bool" and not isinstance(v, bool):
                raise InvalidTypeError(f"{self.name}.{f.name} must be a bool, got {v!r}")
        for name in ("layer_thickness_m", "density_kg_m3", "viscosity_pa_s"):
            if getattr(self, name) <= 0:
                raise InvalidInputError(
                    f"{self.name}.{name} must be > 0, got {getattr(self, name)}"
                )
        for name in (
            "pickup_fraction",
            "spill_fraction",
            "scrape_efficiency",
        ):
            if getattr(self, name) > 1:
                raise InvalidInputError(
                    f"{self.name}.{name} must be in [0, 1], got {getattr(self, name)}"
                )
        if self.friction > 2:
            raise InvalidInputError(f"{self.name}.friction must be in [0, 2], got {self.friction}")
        if self.rigid and (self.coalesce or self.film_deposit_m > 0 or self.pickup_fraction > 0):
            raise InvalidInputError(
                f"{self.name}: a rigid material must have coalesce=False, film_deposit_m=0 "
                "and pickup_fraction=0"
            )
        c = tuple(int(x) for x in self.color_rgb)
        if len(c) != 3 or any(not 0 <= x <= 255 for x in c):
            raise InvalidInputError(f"{self.name}.color_rgb must be 3 ints in [0, 255], got {c}")
        object.__setattr__(self, "color_rgb", c)

    def replace(self, **changes: float) -> Material:
        """A copy with some parameters changed (validated again)."""
        d = asdict(self)
        unknown = set(changes) - set(d)
        if unknown:
            raise InvalidInputError(f"unknown material parameter(s) {sorted(unknown)}")
        d.update(changes)
        return Material(**d)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["color_rgb"] = list(self.color_rgb)
        return d


# ---------------------------------------------------------------------------------------
# Physically argued starting values
# ---------------------------------------------------------------------------------------
#: The physics behind ``yield_stress_pa`` (prefix of each material's rationale).
YIELD_NOTE = (
    "Sets two contact paths (pushwiper.sim.contact), never fitted: a vertical sponge face "
    "holds a layer h = tau_y / (rho g) of paste at lift-off, and the 20 N press pushes "
    "paste at most P r_p / (2 tau_y) into the pores (Bingham plug). "
)
#: Rationale of every parameter of the viscous scaling laws (written into materials.json).
VISCOUS_LAWS: dict[str, str] = {
    "film_deposit_m": "20 um x (eta/eta_ketchup)^0.5: residual film of a dragged "
    "viscous layer grows with viscosity (Derjaguin/Landau-Levich-type sqrt scaling); "
    "20 um is a faint ketchup trace on a table",
    "pickup_fraction": "0.5 x (eta/eta_ketchup)^-0.23: imbibition into the pores slows with viscosity",
    "smear_film_m": "8 um x (eta/eta_ketchup)^0.5: a loaded sponge skin transfers a film "
    "like a dragged blob does (same sqrt viscosity law), below the 20 um visibility "
    "threshold for one ketchup pass, clearly above it for peanut butter",
    "edge_hold_m2": "1e-4 m^2 x (eta/eta_ketchup)^0.1: a ~1 cm x 1 cm bank per metre "
    "of edge before material flows under the compliant sponge edge",
    "spill_fraction": "0.3 x (eta/eta_ketchup)^-0.13: thicker banks yield more slowly",
    "friction": "0.4: wet contact",
    "scrape_efficiency": "scraping removes the surface load of a paste almost completely",
}


def viscous_material(
    name: str,
    viscosity_pa_s: float,
    *,
    layer_thickness_m: float,
    density_kg_m3: float,
    yield_stress_pa: float,
    color_rgb: tuple[int, int, int],
    unseen: bool = False,
    scrape_efficiency: float = 0.95,
) -> Material:
    """A viscous material from the shared scaling laws (:data:`VISCOUS_LAWS`)."""
    r = viscosity_pa_s / ETA_KETCHUP
    return Material(
        name=name,
        viscosity_pa_s=viscosity_pa_s,
        layer_thickness_m=layer_thickness_m,
        density_kg_m3=density_kg_m3,
        film_deposit_m=20e-6 * r**0.5,
        yield_stress_pa=yield_stress_pa,
        pickup_fraction=min(1.0, 0.5 * r**-0.23),
        smear_film_m=8e-6 * r**0.5,
        edge_hold_m2=1e-4 * r**0.1,
        spill_fraction=min(1.0, 0.3 * r**-0.13),
        friction=0.4,
        scrape_efficiency=scrape_efficiency,
        unseen=unseen,
        color_rgb=color_rgb,
    )


def physical_defaults() -> dict[str, tuple[Material, dict[str, str]]]:
    """Physically argued parameter sets with their rationale (before calibration)."""
    out: dict[str, tuple[Material, dict[str, str]]] = {}
    out["ketchup"] = (
        viscous_material(
            "ketchup",
            ETA_KETCHUP,
            layer_thickness_m=2e-3,
            density_kg_m3=1100.0,
            yield_stress_pa=20.0,
            color_rgb=(178, 24, 18),
        ),
        {
            "viscosity_pa_s": "1.0-1.5 Pa s at 10 1/s (Kumbar 2019)",
            "density_kg_m3": "1100 kg/m^3: commercial ketchups 1.10-1.20 g/cm^3 (Kumbar 2019)",
            "yield_stress_pa": YIELD_NOTE
            + "Ketchup: 20 Pa, from the published range of about 14-35 Pa (squeezing-flow "
            "and shear measurements, Campanella & Peleg 1987; Herschel-Bulkley fits, Sharoba "
            "et al. 2005): a vertical face holds h = 1.9 mm, and 2.6 kPa push it at most "
            "13 mm into 0.2 mm pores.",
            "layer_thickness_m": "2 mm: a squeezed ketchup line",
            **VISCOUS_LAWS,
        },
    )
    out["peanut_butter"] = (
        viscous_material(
            "peanut_butter",
            ETA_PEANUT_BUTTER,
            layer_thickness_m=3e-3,
            density_kg_m3=1100.0,
            yield_stress_pa=370.0,
            color_rgb=(196, 140, 70),
            scrape_efficiency=0.9,
        ),
        {
            "viscosity_pa_s": "29.45 Pa s at 10 1/s (Citerne 2001)",
            "density_kg_m3": "1100 kg/m^3: a suspension of peanut solids (1.3-1.4 g/cm^3, "
            "volume fraction 0.6, Citerne 2001) in oil (0.92 g/cm^3)",
            "yield_stress_pa": YIELD_NOTE
            + "Peanut butter: 370 Pa, the apparent yield stress of stabilised ('smooth') "
            "commercial peanut butter (Citerne, Carreau & Moan 2001, Rheol. Acta 40:86; "
            "24 Pa for an unstabilised 100 % peanut paste; vane tests on creamy brands ~1 kPa): "
            "a vertical face holds h = 3.4 cm, more than any bank is deep, and 2.6 kPa push it "
            "at most 0.7 mm into 0.2 mm pores.",
            "layer_thickness_m": "3 mm: a spread paste layer",
            **VISCOUS_LAWS,
            "scrape_efficiency": "0.9: peanut butter clings to the sponge skin",
        },
    )
    out["pepper_sauce"] = (
        viscous_material(
            "pepper_sauce",
            6.0,
            layer_thickness_m=2e-3,
            density_kg_m3=1150.0,
            yield_stress_pa=10.0,
            color_rgb=(70, 45, 30),
            unseen=True,
        ),
        {
            "viscosity_pa_s": "~6 Pa s: black pepper sauce, thickened with starch: between "
            "ketchup and peanut butter",
            "layer_thickness_m": "2 mm",
            "yield_stress_pa": YIELD_NOTE
            + "Black pepper sauce: ~10 Pa, an estimate for a starch-thickened sauce (starch "
            "pastes of a few % show 5-30 Pa); not measured, never fitted.",
            **VISCOUS_LAWS,
            "unseen": "held out for generalisation tests; never trained or calibrated on",
        },
    )
    out["oyster_sauce"] = (
        viscous_material(
            "oyster_sauce",
            0.5,
            layer_thickness_m=1.5e-3,
            density_kg_m3=1200.0,
            yield_stress_pa=2.0,
            color_rgb=(90, 50, 25),
            unseen=True,
        ),
        {
            "viscosity_pa_s": "~0.5 Pa s: oyster sauce, thinner than ketchup: beyond the "
            "training range",
            "layer_thickness_m": "1.5 mm",
            "yield_stress_pa": YIELD_NOTE
            + "Oyster sauce: ~2 Pa, an estimate for a pourable sauce with a weak yield "
            "stress (it flows off a tilted spoon); not measured, never fitted.",
            **VISCOUS_LAWS,
            "unseen": "held out for generalisation tests; never trained or calibrated on",
        },
    )
    out["liquid"] = (
        Material(
            name="liquid",
            viscosity_pa_s=0.002,
            layer_thickness_m=0.6e-3,
            density_kg_m3=1000.0,
            film_deposit_m=4e-6,
            yield_stress_pa=0.0,
            pickup_fraction=0.99,
            smear_film_m=1e-6,
            edge_hold_m2=2e-6,
            spill_fraction=0.8,
            spread_rate_per_s=0.01,
            friction=0.1,
            scrape_efficiency=0.3,
            color_rgb=(200, 120, 40),
        ),
        {
            "viscosity_pa_s": "~2 mPa s: juice or milk",
            "layer_thickness_m": "0.6 mm puddle (capillary-limited spreading)",
            "film_deposit_m": "4 um: low adhesion, below the visibility threshold",
            "yield_stress_pa": "0: a Newtonian liquid (no layer on a vertical face; a film "
            "between two separating surfaces splits about half and half); Darcy flow fills "
            "the whole sponge thickness within a second",
            "pickup_fraction": "0.99: a dry sponge wicks a water film almost completely across its 7 cm face",
            "smear_film_m": "1 um: water stays inside the sponge",
            "edge_hold_m2": "2e-6 m^2 (a 2 mm x 1 mm meniscus): a liquid flows under the edge",
            "spill_fraction": "0.8",
            "spread_rate_per_s": "0.01: a puddle creeps outwards slowly",
            "friction": "0.1: lubricated",
            "scrape_efficiency": "0.3: absorbed liquid needs squeezing",
        },
    )
    out["solid"] = (
        Material(
            name="solid",
            viscosity_pa_s=1e6,
            layer_thickness_m=4e-3,
            density_kg_m3=600.0,
            film_deposit_m=0.0,
            yield_stress_pa=0.0,
            pickup_fraction=0.0,
            smear_film_m=0.0,
            edge_hold_m2=1.0,
            spill_fraction=0.0,
            friction=0.5,
            scrape_efficiency=1.0,
            rigid=True,
            coalesce=False,
            color_rgb=(230, 210, 150),
        ),
        {
            "rigid": "crumbs/cereal disks: rigid bodies, no film, no coalescence, no pick-up",
            "edge_hold_m2": "a rigid piece never spills under the sponge",
            "friction": "0.5: dry",
            "layer_thickness_m": "4 mm thick pieces",
        },
    )
    return out


# ---------------------------------------------------------------------------------------
# The frozen file
# ---------------------------------------------------------------------------------------
@lru_cache(maxsize=4)
def _load(path: str) -> dict[str, Material]:
    p = Path(path)
    if not p.exists():
        raise InvalidInputError(
            f"material file {p} is missing; run scripts/calibrate_materials.py --physical "
            "to write the physically argued values"
        )
    from pushwiper._io import read_json_object

    data = read_json_object(p, InvalidInputError, "material file ")
    if data.get("format") != 1:
        raise InvalidInputError(f"material file {p} has format {data.get('format')}, expected 1")
    out = {}
    try:
        for name, entry in data["materials"].items():
            params = dict(entry["params"])
            params["color_rgb"] = tuple(params["color_rgb"])
            out[name] = Material(**params)
    except (KeyError, TypeError, AttributeError) as exc:  # Material validates the values
        raise InvalidInputError(
            f"material file {p} must map 'materials' to {{name: {{'params': {{...}}}}}}: {exc!r}"
        ) from exc
    return out


def load_materials(path: str | Path | None = None) -> dict[str, Material]:
    """All materials of a frozen parameter file (default: the packaged ``materials.json``)."""
    return dict(_load(str(path or MATERIALS_JSON)))


def get_material(name: str | Material, path: str | Path | None = None) -> Material:
    """The frozen :class:`Material` called ``name`` (a ``Material`` is returned as is)."""
    if isinstance(name, Material):
        return name
    if not isinstance(name, str):
        raise InvalidTypeError(f"material must be a name or a Material, got {type(name).__name__}")
    mats = _load(str(path or MATERIALS_JSON))
    if name not in mats:
        raise UnknownNameError(f"unknown material {name!r}; known: {', '.join(sorted(mats))}")
    return mats[name]


def material_names() -> tuple[str, ...]:
    """Names in the frozen file (training, then others)."""
    return tuple(_load(str(MATERIALS_JSON)))


def materials_document(
    materials: dict[str, tuple[Material, dict[str, str]]],
    calibration: dict | None = None,
) -> dict:
    """The JSON document of a parameter file (materials with rationale + calibration)."""
    return {
        "format": 1,
        "note": "Frozen stain-proxy parameters. Change a value only with a physical reason "
        "recorded in its rationale; ketchup/peanut_butter film_deposit_m are fitted only "
        "against the paper's Full-Cover results (scripts/calibrate_materials.py).",
        "materials": {
            name: {"params": m.to_dict(), "rationale": why} for name, (m, why) in materials.items()
        },
        "calibration": calibration or {"status": "not calibrated: physical defaults"},
    }


class _Materials(Mapping[str, Material]):
    """Read-only mapping name -> Material over the packaged frozen file (loaded lazily)."""

    def __getitem__(self, name: str) -> Material:
        return get_material(name)

    def __iter__(self) -> Iterator[str]:
        return iter(_load(str(MATERIALS_JSON)))

    def __len__(self) -> int:
        return len(_load(str(MATERIALS_JSON)))


#: All frozen materials by name (``MATERIALS["ketchup"]``).
MATERIALS: Mapping[str, Material] = _Materials()
