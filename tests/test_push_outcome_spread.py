"""scripts/push_outcome_spread.py: the per-source summary against hand arithmetic."""

from __future__ import annotations

import statistics

import pytest


def test_summary_is_the_mean_over_cases_of_best_minus_mean_sd_and_stop_splits(load_script):
    pos = load_script("push_outcome_spread")
    results = [
        {"samples": [(50.0, False), (70.0, True), (60.0, False)], "1 mm": [(60.0, False)] * 3},
        {
            "samples": [(80.0, True), None, (90.0, True)],
            "1 mm": [(61.0, False), (59.0, False), None],
        },
        {"samples": [None, (10.0, False), None], "1 mm": [None, None, (1.0, True)]},  # < 2 kept
    ]
    rows = {r[0]: r[1:] for r in pos.summarise(results)}
    gain, sd, split, n = rows["samples"]
    # case 1: best 70 - mean 60 = 10, sd 10, the stop splits; case 2: 90 - 85 = 5, sd 7.07
    assert n == 2 and split == 1
    assert gain == pytest.approx(7.5)
    assert sd == pytest.approx((10.0 + statistics.stdev([80.0, 90.0])) / 2)
    gain, sd, split, n = rows["1 mm"]
    assert (n, split) == (2, 0)
    assert gain == pytest.approx(0.5) and sd == pytest.approx(statistics.stdev([61.0, 59.0]) / 2)


@pytest.mark.parametrize(
    "argv", [["--materials", "mustard"], ["--samples", "1"], ["--jitter_mm", "0"], ["--cases", "0"]]
)
def test_bad_arguments_are_refused_by_name(argv, capsys, load_script):
    pos = load_script("push_outcome_spread")
    with pytest.raises(SystemExit):
        pos.main(argv)
    err = capsys.readouterr().err
    assert "--" in err


def test_picture_draws_each_panel_side_by_side(tmp_path, load_script):
    import cv2
    import numpy as np

    from pushwiper.frames import CaptureFrame

    pos = load_script("push_outcome_spread")
    mask = np.zeros((120, 160), bool)
    mask[40:80, 60:100] = True
    frame = CaptureFrame.orthographic(mask.shape, (0.16, 0.12))
    line = np.column_stack([np.linspace(-0.05, 0.0, 16), np.zeros(16), np.zeros(16)])
    case = {"samples": [(10.0, False), (90.0, True)], "_picture": [mask, frame, [line, -line]]}
    pos.picture(str(tmp_path / "s.png"), [("a", case), ("b", case)])
    img = cv2.imread(str(tmp_path / "s.png"))
    assert img.shape == (120, 320, 3)
    # the stain is grey and the two strokes are drawn in two different colours
    left = img[:, :160]
    colours = {tuple(int(c) for c in px) for px in left.reshape(-1, 3)}
    assert (150, 150, 150) in colours and len(colours) > 4
