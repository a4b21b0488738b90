"""Every number quoted from the Push-Wiper paper, each with the place it stands in.

One source: the evaluation (:mod:`pushwiper.evaluation`), the curved-surface table
(:mod:`pushwiper.curved_eval`), the library defaults that follow the paper (stop rule,
controller set-point, sponge, actions per stroke) and the tests read them from here.
Section numbers follow the paper's layout (III = Push-Wiper Framework, IV = Experiments;
IV-A Experimental Setup, IV-B Baselines and Implementation, IV-C Cleaning results of three
methods, IV-D curved surfaces, IV-E unseen objects and stains, IV-F post-processing).
Tables are numbered in the order they appear: I (main), II (curved), III (unseen),
IV (post-processing).

Cleaning scores are ``(mean, std)`` over the paper's real-robot trials, in percent,
except Table IV, which gives ``(without post-processing, with post-processing)`` means.
This module imports nothing: any layer may read it.
"""

from __future__ import annotations

# -- IV-A Experimental Setup ------------------------------------------------------------
#: Sponge block, long side [m] ("an 11 cm x 7 cm sponge block", Platform).
SPONGE_LENGTH_M = 0.11
#: Sponge block, short side [m] (Platform).
SPONGE_WIDTH_M = 0.07
#: A "simple" layout holds one connected region under this fraction of the image (Tasks).
SIMPLE_AREA_FRACTION = 0.20
#: Ketchup's apparent viscosity at 10 1/s [Pa s], the range quoted (Metrics).
VISCOSITY_KETCHUP_PA_S = (1.0, 1.5)
#: Peanut butter's apparent viscosity at 10 1/s [Pa s] (Metrics: 29452 mPa s).
VISCOSITY_PEANUT_BUTTER_PA_S = 29.452

# -- IV-B Baselines and Implementation --------------------------------------------------
#: Actions per plan, n (Implementation).
N_ACTIONS = 16
#: Diffusion steps in training and at inference (DDIM, Implementation).
DIFFUSION_TRAIN_STEPS = 100
DIFFUSION_INFERENCE_STEPS = 10
#: Hybrid force-position controller rate [Hz] (Implementation).
CONTROL_RATE_HZ = 100.0
#: Normal force set-point F_z^des [N] (Implementation).
FORCE_SETPOINT_N = 20.0
#: Gathering stops once the detected stain area drops below this many pixels, q_th
#: (Implementation; also III-B, "until the stain area drops below q_th").
Q_TH_PX = 100
#: Demonstrations (Data Collection): tasks per training material, simple / complex per
#: material, and pushing trajectories in all.
DEMO_TASKS_PER_MATERIAL = 75
DEMO_SIMPLE_PER_MATERIAL = 25
DEMO_COMPLEX_PER_MATERIAL = 50
DEMO_TRAJECTORIES = 448

# -- Table I (IV-C): CS of three methods on ketchup and peanut butter ----------------------
#: ``(method, material, layout) -> (mean, std)``; "avg" = both layouts, "overall" = both
#: materials.
TABLE_I_MAIN: dict[tuple[str, str, str], tuple[float, float]] = {
    ("fc", "ketchup", "simple"): (54.24, 20.98),
    ("fc", "ketchup", "complex"): (53.77, 11.99),
    ("fc", "ketchup", "avg"): (53.99, 18.13),
    ("fc", "peanut_butter", "simple"): (16.46, 31.41),
    ("fc", "peanut_butter", "complex"): (6.11, 38.45),
    ("fc", "peanut_butter", "avg"): (11.28, 34.58),
    ("fc", "overall", "avg"): (32.64, 34.76),
    ("po", "ketchup", "simple"): (55.33, 17.88),
    ("po", "ketchup", "complex"): (60.75, 6.60),
    ("po", "ketchup", "avg"): (58.04, 13.54),
    ("po", "peanut_butter", "simple"): (38.41, 16.13),
    ("po", "peanut_butter", "complex"): (25.58, 12.90),
    ("po", "peanut_butter", "avg"): (31.99, 15.67),
    ("po", "overall", "avg"): (44.98, 19.44),
    ("push_wiper", "ketchup", "simple"): (90.43, 4.79),
    ("push_wiper", "ketchup", "complex"): (94.18, 3.16),
    ("push_wiper", "ketchup", "avg"): (92.30, 4.73),
    ("push_wiper", "peanut_butter", "simple"): (85.79, 9.69),
    ("push_wiper", "peanut_butter", "complex"): (89.13, 4.88),
    ("push_wiper", "peanut_butter", "avg"): (87.46, 7.66),
    ("push_wiper", "overall", "avg"): (89.88, 6.80),
}
#: Push-Wiper's mean wall-clock run time per trial [s], to the stop rule (IV-C).
RUNTIME_S = 130.0

# -- Table II (IV-D): CS on unseen curved surfaces ---------------------------------------
#: ``(surface, material) -> (mean, std)``; "avg" = both materials.
TABLE_II_CURVED: dict[tuple[str, str], tuple[float, float]] = {
    ("convex", "ketchup"): (95.27, 0.77),
    ("convex", "peanut_butter"): (87.63, 8.31),
    ("convex", "avg"): (91.45, 6.86),
    ("concave", "ketchup"): (94.75, 2.86),
    ("concave", "peanut_butter"): (92.10, 2.58),
    ("concave", "avg"): (93.42, 2.93),
}
#: Complex-stain trials per surface and material (IV-D: "10 ... (5 ketchup, 5 peanut butter)").
CURVED_TRIALS_PER_MATERIAL = 5

# -- Table III (IV-E): CS on unseen objects and stains -------------------------------------
#: ``kind -> (mean, std)``; "cvs" = the combination of unseen viscous stains.
TABLE_III_UNSEEN: dict[str, tuple[float, float]] = {
    "solid": (100.0, 0.0),
    "liquid": (92.62, 7.43),
    "cvs": (94.42, 3.80),
}
#: Solid disks placed on the table per trial (IV-E).
SOLID_DISKS = 5

# -- Table IV (IV-F): without vs with post-processing --------------------------------------
#: ``material -> (mean CS without, mean CS with post-processing)``; "avg" = both.
TABLE_IV_POST: dict[str, tuple[float, float]] = {
    "ketchup": (93.76, 100.0),
    "peanut_butter": (85.12, 98.51),
    "avg": (89.44, 99.25),
}
#: Trials per material (IV-F: "Five trials are conducted for ketchup and peanut butter").
POST_TRIALS_PER_MATERIAL = 5

#: The tables by the names :mod:`pushwiper.evaluation` prints them under.
PAPER: dict[str, object] = {
    "main": TABLE_I_MAIN,
    "unseen": TABLE_III_UNSEEN,
    "post": TABLE_IV_POST,
    "curved": TABLE_II_CURVED,
    "runtime_s": RUNTIME_S,
}

__all__ = [
    "CONTROL_RATE_HZ",
    "CURVED_TRIALS_PER_MATERIAL",
    "DEMO_COMPLEX_PER_MATERIAL",
    "DEMO_SIMPLE_PER_MATERIAL",
    "DEMO_TASKS_PER_MATERIAL",
    "DEMO_TRAJECTORIES",
    "DIFFUSION_INFERENCE_STEPS",
    "DIFFUSION_TRAIN_STEPS",
    "FORCE_SETPOINT_N",
    "N_ACTIONS",
    "PAPER",
    "POST_TRIALS_PER_MATERIAL",
    "Q_TH_PX",
    "RUNTIME_S",
    "SIMPLE_AREA_FRACTION",
    "SOLID_DISKS",
    "SPONGE_LENGTH_M",
    "SPONGE_WIDTH_M",
    "TABLE_III_UNSEEN",
    "TABLE_II_CURVED",
    "TABLE_IV_POST",
    "TABLE_I_MAIN",
    "VISCOSITY_KETCHUP_PA_S",
    "VISCOSITY_PEANUT_BUTTER_PA_S",
]
