"""Every example in ``examples/`` runs headless and does what its docstring says.

Each example runs as its own process (as a reader would start it), headless
(``SDL_VIDEODRIVER=dummy``, ``MPLBACKEND=Agg``), in ``tmp_path`` with every file it
writes directed there, and must exit 0 *and* show one property of its result: a
picture written, the stain shrinking, the force held at the set-point. The default
invocations (each a few seconds on 2 cores) are in the default run; the other
invocations the examples' docstrings document are marked ``slow``.
"""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
TIMEOUT_S = 120  # the budget is 60 s per example on 2 cores; this only stops a hang


def run_example(name: str, *args: str, cwd: Path) -> str:
    """Run ``examples/<name>`` headless in ``cwd``; return its stdout, fail on a non-zero exit."""
    env = dict(
        os.environ,
        SDL_VIDEODRIVER="dummy",
        SDL_AUDIODRIVER="dummy",
        MPLBACKEND="Agg",
        OMP_NUM_THREADS="1",
    )
    proc = subprocess.run(
        [sys.executable, str(EXAMPLES / name), *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    assert proc.returncode == 0, (
        f"{name} {' '.join(args)} exited {proc.returncode}\n"
        f"--- stdout ---\n{proc.stdout[-3000:]}\n--- stderr ---\n{proc.stderr[-3000:]}"
    )
    return proc.stdout


def assert_png(path: Path) -> None:
    assert path.is_file(), f"{path} was not written"
    assert path.read_bytes()[:8] == PNG_MAGIC, f"{path} is not a PNG"


def stain_pixels(out: str) -> list[int]:
    """The ``stain px  a -> b [-> c]`` counts an example prints."""
    m = re.search(r"^stain px\s+([\d\s>-]+)", out, re.M)
    assert m, f"no 'stain px' line in:\n{out}"
    return [int(n) for n in re.findall(r"\d+", m.group(1))]


def need(*modules: str) -> None:
    """Skip when an optional third-party dependency of the example is not installed."""
    for mod in modules:
        if importlib.util.find_spec(mod) is None:
            pytest.skip(f"{mod} not installed (an optional extra)")


# --- what each example must show ---------------------------------------------------


def check_proxy(out: str, tmp_path: Path) -> None:
    px = stain_pixels(out)
    assert px[-1] < px[0], f"stain did not shrink: {px}"
    cs = float(re.search(r"^CS final\s+(-?[\d.]+)", out, re.M).group(1))
    assert 0.0 < cs <= 100.0
    pngs = sorted((tmp_path / "runs").rglob("pictures/*.png"))
    assert pngs, "no report pictures written"
    for p in pngs:
        assert_png(p)


def check_curved(out: str, tmp_path: Path) -> None:
    px = stain_pixels(out)
    assert px[-1] < px[0], f"stain did not shrink: {px}"
    rms = float(re.search(r"^\|F - 20 N\|\s+([\d.]+) N rms", out, re.M).group(1))
    assert rms < 1.0, f"force not held at the set-point: {rms} N rms"
    (run,) = (tmp_path / "runs").iterdir()
    assert_png(run / "force.png")
    assert_png(run / "tool_path.png")


def check_png_out(name: str) -> Callable[[str, Path], None]:
    def check(out: str, tmp_path: Path) -> None:
        assert f"wrote {tmp_path / name}" in out
        assert_png(tmp_path / name)

    return check


def check_ur7e_dry_run(out: str, tmp_path: Path) -> None:
    assert "(dry run)" in out
    assert re.search(r"^\s+IK/joint checks\s+passed$", out, re.M), out
    assert int(re.search(r"samples (\d+),", out).group(1)) > 0


def check_ur7e_fake(out: str, tmp_path: Path) -> None:
    strokes = re.findall(r"stroke \d+: .*fault (\S+), force ([\d.]+) \+- ([\d.]+) N", out)
    assert len(strokes) == 3, out  # --max-strokes defaults to 3
    for fault, mean, _std in strokes:
        assert fault == "None", f"stroke fault {fault}"
        assert abs(float(mean) - 20.0) < 1.0, f"tracking force {mean} N, set-point 20 N"


# (example, arguments given with ``{tmp}`` for tmp_path, optional modules, check)
DEFAULT_RUNS = [
    ("01_clean_in_proxy.py", ["--output_dir", "{tmp}/runs"], ("pymunk", "torch"), check_proxy),
    (
        "02_clean_curved_pinocchio.py",
        ["--output_dir", "{tmp}/runs"],
        ("pinocchio", "pymunk", "torch", "matplotlib"),
        check_curved,
    ),
    (
        "03_aspi_curved_surfaces.py",
        ["--out", "{tmp}/aspi.png"],
        ("matplotlib",),
        check_png_out("aspi.png"),
    ),
    (
        "04_force_control_spring.py",
        ["--out", "{tmp}/force.png"],
        ("matplotlib",),
        check_png_out("force.png"),
    ),
    ("05_clean_ur7e.py", ["--fake", "--dry-run"], ("cv2",), check_ur7e_dry_run),
    ("05_clean_ur7e.py", ["--fake"], ("cv2",), check_ur7e_fake),
    (
        "05_clean_ur7e.py",
        ["--fake", "--dry-run", "--planner", "policy_proxy", "--material", "ketchup"],
        ("cv2", "torch", "pymunk"),
        check_ur7e_dry_run,
    ),
    (
        "05_clean_ur7e.py",
        ["--fake", "--dry-run", "--planner", "policy_guard", "--material", "peanut_butter"],
        ("cv2", "torch", "pymunk"),
        check_ur7e_dry_run,
    ),
]

# the other invocations the examples' docstrings show
SLOW_RUNS = [
    (
        "01_clean_in_proxy.py",
        ["--planner", "expert", "--material", "peanut_butter", "--output_dir", "{tmp}/runs"],
        ("pymunk",),
        check_proxy,
    ),
    (
        "02_clean_curved_pinocchio.py",
        ["--surface", "concave", "--planner", "expert", "--output_dir", "{tmp}/runs"],
        ("pinocchio", "pymunk", "matplotlib"),
        check_curved,
    ),
    (
        "04_force_control_spring.py",
        ["--k", "3e4", "--out", "{tmp}/force.png"],
        ("matplotlib",),
        check_png_out("force.png"),
    ),
]


def _id(case) -> str:
    name, args, _, _ = case
    shown, skip = [], False
    for a in args:  # the output paths are the same in every case: leave them out
        if not skip and a not in ("--output_dir", "--out"):
            shown.append(a)
        skip = a in ("--output_dir", "--out")
    return " ".join([name.removesuffix(".py"), *shown])


def _run_case(case, tmp_path: Path) -> None:
    name, args, modules, check = case
    need(*modules)
    out = run_example(name, *(a.format(tmp=tmp_path) for a in args), cwd=tmp_path)
    check(out, tmp_path)


@pytest.mark.parametrize("case", DEFAULT_RUNS, ids=_id)
def test_example_default_run(case, tmp_path: Path) -> None:
    _run_case(case, tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("case", SLOW_RUNS, ids=_id)
def test_example_documented_variant(case, tmp_path: Path) -> None:
    _run_case(case, tmp_path)


def test_every_example_is_numbered_and_run() -> None:
    """Examples are ``NN_name.py``, numbered 01, 02, ... in reading order, and all tested."""
    names = sorted(p.name for p in EXAMPLES.glob("*.py"))
    assert names, "no examples found"
    numbers = [re.match(r"(\d\d)_[a-z0-9_]+\.py$", n) for n in names]
    assert all(numbers), (
        f"unnumbered examples: {[n for n, m in zip(names, numbers, strict=True) if not m]}"
    )
    assert [int(m.group(1)) for m in numbers] == list(range(1, len(names) + 1)), names
    assert {case[0] for case in DEFAULT_RUNS} == set(names)


def test_example_01_names_the_run_after_a_layout_png_stem(tmp_path: Path) -> None:
    """``--layout masks/my mask.png``: one run folder ``ketchup_my_mask_...`` in the output."""
    need("pymunk", "cv2")
    import cv2
    import numpy as np

    mask = np.zeros((480, 640), np.uint8)
    mask[200:280, 260:380] = 255
    png = tmp_path / "masks" / "my mask.png"
    png.parent.mkdir()
    cv2.imwrite(str(png), mask)
    args = ["--layout", str(png), "--planner", "expert", "--max_strokes", "1", "--no_post"]
    run_example("01_clean_in_proxy.py", *args, "--output_dir", "runs", cwd=tmp_path)
    (run,) = (tmp_path / "runs").iterdir()
    assert run.name.startswith("expert_ketchup_my_mask_0_") and (run / "run.json").is_file()


def test_examples_take_the_fc_planner_they_offer(tmp_path: Path) -> None:
    """``--planner fc`` (offered by both examples' --help) once raised a TypeError: the
    registry passed ``seed`` on to the sweep function at the first plan."""
    need("pymunk", "torch", "pinocchio", "matplotlib")
    args = ["--planner", "fc", "--max_strokes", "1", "--output_dir", "runs"]
    out = run_example("01_clean_in_proxy.py", *args, "--no_post", cwd=tmp_path)
    assert re.search(r"^strokes\s+1\b", out, re.M), out
    out = run_example("02_clean_curved_pinocchio.py", *args, cwd=tmp_path)
    assert re.search(r"^strokes\s+1 ", out, re.M), out


def test_example_02_reports_a_refused_planner_instead_of_crashing(tmp_path: Path) -> None:
    """PO's synthesised sweeps turn the wrist past its joint range on the cylinder: every
    stroke is refused before anything moves; the example says why and plots nothing
    (it used to fail in the tool-path plot on an empty list of reports)."""
    need("pymunk", "pinocchio", "matplotlib")
    args = ["--planner", "po_synth", "--seed", "1", "--max_strokes", "1"]
    out = run_example("02_clean_curved_pinocchio.py", *args, "--output_dir", "runs", cwd=tmp_path)
    assert re.search(r"^strokes\s+0 \(refused\)", out, re.M), out
    assert re.search(r"^refused\s+trajectory refused \(joint_", out, re.M), out
    assert "plots        none: no stroke was executed" in out


def test_example_02_refuses_the_teacher_up_front(tmp_path: Path) -> None:
    """The look-ahead teacher simulates a flat proxy episode: on the cylinder it is
    refused before anything is built (exit 2, the curved table's reason)."""
    proc = subprocess.run(
        [sys.executable, str(EXAMPLES / "02_clean_curved_pinocchio.py"), "--planner", "teacher"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    assert proc.returncode == 2 and "flat proxy episode" in proc.stderr, proc.stderr
    assert not (tmp_path / "runs").exists()
