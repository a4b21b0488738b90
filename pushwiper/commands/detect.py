"""Detect the stain in a camera image and describe it.

Writes the bool stain mask as a 0/255 PNG (atomically) and prints the stain area [px],
the maximum spatial diameter D [px, and m when the field of view is given], the number
of connected regions K and the paper's layout class (simple / complex).

Examples:
  pushwiper detect table.png
  pushwiper detect table.png --output out/mask.png --frame.width_m 0.50 --frame.height_m 0.40
  pushwiper detect table.png --clean clean_table.png --save_config detector.json
  pushwiper detect next.png --config detector.json
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pushwiper.commands import _args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("image", metavar="IMAGE", help="camera image (PNG/JPEG, read as BGR)")
    parser.add_argument(
        "--output",
        metavar="PATH",
        default=None,
        help="mask PNG to write (default: IMAGE's name with '_mask.png', beside it)",
    )
    parser.add_argument(
        "--config",
        metavar="JSON",
        default=None,
        help="detector configuration: a JSON file (as --save_config writes) or inline JSON; "
        "default: the built-in rules for red, brown and dark stains on a light table",
    )
    parser.add_argument(
        "--clean",
        metavar="IMAGE",
        default=None,
        help="photo of the clean table from the same pose and light: fit the detector "
        "to this pair (calibrate_detector) instead of using --config",
    )
    parser.add_argument(
        "--save_config",
        metavar="PATH",
        default=None,
        help="write the detector configuration used (e.g. the calibrated one) as JSON",
    )
    parser.add_argument(
        "--frame.width_m",
        dest="frame_width_m",
        metavar="M",
        type=float,
        default=None,
        help="width of the imaged area along image columns [m] (with --frame.height_m: "
        "report D in metres, orthographic camera)",
    )
    parser.add_argument(
        "--frame.height_m",
        dest="frame_height_m",
        metavar="M",
        type=float,
        default=None,
        help="height of the imaged area along image rows [m]",
    )
    parser.add_argument(
        "--min_area",
        metavar="PX",
        type=_args.int_in(1, 10**9),
        default=1,
        help="smallest region counted in K and the layout class [px] (default 1)",
    )


def _read_image(path: str, name: str):
    import cv2

    from pushwiper.errors import InvalidInputError

    if not Path(path).is_file():
        raise InvalidInputError(f"{name} {path!r} does not exist or is not a file")
    img = cv2.imread(path, cv2.IMREAD_COLOR)
    if img is None:
        raise InvalidInputError(f"{name} {path!r} cannot be read as an image")
    return img


def _load_config(text: str):
    from pushwiper.errors import InvalidInputError
    from pushwiper.mask import DetectorConfig

    if text.lstrip().startswith("{"):
        return DetectorConfig.from_json(text)
    path = Path(text)
    if not path.is_file():
        raise InvalidInputError(f"--config {text!r} is neither a JSON file nor inline JSON")
    return DetectorConfig.from_json(path.read_text(encoding="utf-8"))


def run(args: argparse.Namespace) -> int:
    from pushwiper._io import atomic_write_text, refuse_overwriting_inputs, write_png
    from pushwiper._validate import positive
    from pushwiper.errors import InvalidInputError
    from pushwiper.frames import CaptureFrame
    from pushwiper.mask import calibrate_detector, classify_layout, detect_stain
    from pushwiper.objective import aggregation_cost, components, diameter

    if (args.frame_width_m is None) != (args.frame_height_m is None):
        raise InvalidInputError("give both --frame.width_m and --frame.height_m, or neither")
    if args.frame_width_m is not None:
        positive(args.frame_width_m, "--frame.width_m")
        positive(args.frame_height_m, "--frame.height_m")
    if args.clean is not None and args.config is not None:
        raise InvalidInputError("give --config or --clean, not both")
    image = _read_image(args.image, "IMAGE")
    config = None
    if args.config is not None:
        config = _load_config(args.config)
    elif args.clean is not None:
        config = calibrate_detector(_read_image(args.clean, "--clean"), image)

    mask = detect_stain(image, config)
    frame = None
    if args.frame_width_m is not None:
        frame = CaptureFrame.orthographic(mask.shape, (args.frame_width_m, args.frame_height_m))

    src = Path(args.image)
    out = Path(args.output) if args.output else src.with_name(f"{src.stem}_mask.png")
    if out.suffix.lower() != ".png":
        raise InvalidInputError(
            f"--output {str(out)!r}: the mask is written as PNG; end it in .png"
        )
    inputs = {"IMAGE": args.image, "--clean": args.clean}
    if args.config is not None and not args.config.lstrip().startswith("{"):
        inputs["--config"] = args.config
    refuse_overwriting_inputs(out, "--output", inputs)
    if args.save_config:
        refuse_overwriting_inputs(args.save_config, "--save_config", {**inputs, "--output": out})
    write_png(out, mask)
    if args.save_config:
        from pushwiper.mask import default_detector_config

        atomic_write_text(args.save_config, (config or default_detector_config()).to_json())

    area = int(mask.sum())
    d = diameter(mask, frame)
    k = components(mask, min_area=args.min_area)
    print(f"mask: {out}")
    print(f"area_px: {area} ({100.0 * area / mask.size:.2f} % of the image)")
    print(f"D_px: {d.pixels:.2f}")
    print(
        f"D_m: {d.metres:.4f}"
        if d.metres is not None
        else "D_m: n/a (give --frame.width_m and --frame.height_m)"
    )
    print(f"K: {k}")
    if area:
        unit = "m" if frame is not None else "px"
        cost = aggregation_cost(mask, frame=frame, min_area=args.min_area)
        print(f"J_{unit}: {cost:.4f}")
        print(f"layout: {classify_layout(mask, min_area=args.min_area)}")
    else:
        print("layout: none (no stain detected)")
    return 0
