"""The ``pushwiper`` command line: --help everywhere, ``detect`` end to end."""

from __future__ import annotations

import importlib
import importlib.util
import json
import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from pushwiper.cli import COMMANDS, main
from pushwiper.frames import CaptureFrame
from pushwiper.mask import classify_layout, default_detector_config, detect_stain
from pushwiper.mask_synth import render_clean_table, render_scene
from pushwiper.objective import aggregation_cost, components, diameter

PRESENT = [
    name for name, (module, _) in COMMANDS.items() if importlib.util.find_spec(module) is not None
]


def parse_report(text: str) -> dict[str, str]:
    return dict(
        (m.group(1), m.group(2).strip())
        for m in re.finditer(r"^([A-Za-z_]+): (.*)$", text, re.MULTILINE)
    )


def test_top_level_help_in_subprocess() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "pushwiper.cli", "--help"],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout
    assert out.startswith("usage: pushwiper")
    for name in PRESENT:
        assert name in out


def test_no_command_prints_help(capsys) -> None:
    assert main([]) == 0
    assert "usage: pushwiper" in capsys.readouterr().out


def test_detect_is_present() -> None:
    assert "detect" in PRESENT


@pytest.mark.parametrize("name", PRESENT)
def test_subcommand_help(name: str, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main([name, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: pushwiper {name}")


def test_unknown_command_exits_with_usage_error(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["no-such-command"])
    assert exc.value.code == 2
    assert "invalid choice" in capsys.readouterr().err


@pytest.fixture(scope="module")
def scene_png(tmp_path_factory) -> tuple[Path, Path, np.ndarray]:
    folder = tmp_path_factory.mktemp("detect")
    sc = render_scene(seed=21, light_seed=21)
    image, clean = folder / "table.png", folder / "clean.png"
    cv2.imwrite(str(image), sc.image_bgr)
    cv2.imwrite(str(clean), render_clean_table(light_seed=21))
    return image, clean, sc.truth


def test_detect_end_to_end(scene_png, tmp_path, capsys) -> None:
    image, _, truth = scene_png
    out = tmp_path / "nested" / "mask.png"
    rc = main(
        [
            "detect",
            str(image),
            "--output",
            str(out),
            "--frame.width_m",
            "0.5",
            "--frame.height_m",
            "0.4",
        ]
    )
    assert rc == 0
    report = parse_report(capsys.readouterr().out)
    written = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
    assert written.dtype == np.uint8 and set(np.unique(written)) <= {0, 255}
    mask = written > 0
    # the PNG is exactly what the library computes from the same image
    expected = detect_stain(cv2.imread(str(image)))
    assert np.array_equal(mask, expected)
    tp = np.count_nonzero(mask & truth)
    assert tp / truth.sum() >= 0.95 and tp / mask.sum() >= 0.95
    frame = CaptureFrame.orthographic(mask.shape, (0.5, 0.4))
    d = diameter(mask, frame)
    assert report["mask"] == str(out)
    assert int(report["area_px"].split()[0]) == mask.sum()
    assert float(report["D_px"]) == pytest.approx(d.pixels, abs=0.005)
    assert float(report["D_m"]) == pytest.approx(d.metres, abs=5e-5)
    assert int(report["K"]) == components(mask)
    assert float(report["J_m"]) == pytest.approx(aggregation_cost(mask, frame=frame), abs=5e-5)
    assert report["layout"] == classify_layout(mask)
    assert not [p for p in out.parent.iterdir() if p.name != "mask.png"]  # no temp files


def test_detect_default_output_and_no_frame(scene_png, tmp_path, capsys) -> None:
    image, _, _ = scene_png
    local = tmp_path / "photo.png"
    local.write_bytes(image.read_bytes())
    assert main(["detect", str(local)]) == 0
    report = parse_report(capsys.readouterr().out)
    assert (tmp_path / "photo_mask.png").is_file()
    assert report["D_m"].startswith("n/a")
    assert "J_px" in report


def test_detect_calibrate_save_and_reuse_config(scene_png, tmp_path, capsys) -> None:
    image, clean, truth = scene_png
    cfg_path = tmp_path / "detector.json"
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    assert (
        main(
            [
                "detect",
                str(image),
                "--clean",
                str(clean),
                "--save_config",
                str(cfg_path),
                "--output",
                str(a),
            ]
        )
        == 0
    )
    saved = json.loads(cfg_path.read_text())
    assert saved["rules"] and all(r["space"] == "lab" for r in saved["rules"])
    assert main(["detect", str(image), "--config", str(cfg_path), "--output", str(b)]) == 0
    ma, mb = cv2.imread(str(a), 0) > 0, cv2.imread(str(b), 0) > 0
    assert np.array_equal(ma, mb)
    tp = np.count_nonzero(ma & truth)
    assert tp / truth.sum() >= 0.95 and tp / ma.sum() >= 0.95
    capsys.readouterr()


def test_detect_inline_json_config(scene_png, tmp_path, capsys) -> None:
    image, _, _ = scene_png
    out = tmp_path / "m.png"
    inline = default_detector_config().to_json()
    assert main(["detect", str(image), "--config", inline, "--output", str(out)]) == 0
    assert np.array_equal(cv2.imread(str(out), 0) > 0, detect_stain(cv2.imread(str(image))))
    capsys.readouterr()


def test_detect_clean_table_reports_no_stain(tmp_path, capsys) -> None:
    img = tmp_path / "clean.png"
    cv2.imwrite(str(img), render_clean_table((96, 96), light_seed=2))
    assert main(["detect", str(img)]) == 0
    report = parse_report(capsys.readouterr().out)
    assert report["area_px"].startswith("0 ")
    assert report["K"] == "0"
    assert report["layout"].startswith("none")


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--frame.width_m", "0.5"], "both --frame.width_m and --frame.height_m"),
        (["--frame.width_m", "-0.5", "--frame.height_m", "0.4"], "--frame.width_m"),
        (["--config", '{"rules": []}'], "rules"),
        (["--config", "missing.json"], "neither a JSON file"),
        (["--config", "x.json", "--clean", "y.png"], "not both"),
    ],
)
def test_detect_bad_options_return_2(scene_png, tmp_path, capsys, extra, message) -> None:
    image, _, _ = scene_png
    assert main(["detect", str(image), "--output", str(tmp_path / "m.png"), *extra]) == 2
    assert message in capsys.readouterr().err


def test_detect_missing_image_returns_2(tmp_path, capsys) -> None:
    assert main(["detect", str(tmp_path / "none.png")]) == 2
    assert "does not exist" in capsys.readouterr().err
    bad = tmp_path / "bad.png"
    bad.write_text("not an image")
    assert main(["detect", str(bad)]) == 2
    assert "cannot be read" in capsys.readouterr().err
