"""Build the PO training set: global sweeps synthesised for the Push-Wiper demo masks.

For every push of a Push-Wiper demonstration dataset (:class:`DemoDataset`, written by
``pushwiper collect``) the mask it was planned from is read back and the PO supervision
for that same mask is synthesised with :func:`pushwiper.baselines.po_synthesis.synthesise_sweep`.
The result is a dataset of the same layout, frame and episode structure whose actions
are global sweeps instead of segmented pushes, so PO and Push-Wiper are trained on the
same observations (paper: "on the same binary stain-map domain").

Run as a script::

    python -m pushwiper.baselines.po_dataset DEMO_ROOT OUT_ROOT [--lane_spacing 0.09]
"""

from __future__ import annotations

import argparse
import logging
import os

from pushwiper.baselines.po_synthesis import SweepConfig, synthesise_sweep
from pushwiper.errors import InvalidInputError, NothingToClean
from pushwiper.frames import view_from_height

logger = logging.getLogger(__name__)


def build_po_dataset(
    demo_root: str | os.PathLike,
    out_root: str | os.PathLike,
    config: SweepConfig | None = None,
    *,
    progress: bool = True,
) -> dict:
    """Write the PO dataset for ``demo_root`` into ``out_root`` (resumable by episode key).

    Returns counts: episodes, frames written, frames skipped (empty masks).
    """
    from pushwiper.policy.dataset import DemoDataset, DemoWriter

    config = config or SweepConfig()
    ds = DemoDataset(demo_root)
    frame = ds.frame
    full = "observation.mask_full" in ds.info["features"]
    writer_frame = frame if full else frame.resized(ds.image_shape)
    writer = DemoWriter(
        out_root,
        frame=writer_frame,
        robot_type="pushwiper_po_synthesis",
        image_shape=ds.image_shape,
        store_full_mask=full,
        on_partial="discard",
    )
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(ds.episodes), desc="po dataset", unit="episode")
    written = skipped = 0
    try:
        for ep in ds.episodes:
            key = f"po/{ep['key']}"
            if writer.has_episode(key) or ep["length"] == 0:
                if bar:
                    bar.update(1)
                continue
            masks, states = ds.full_masks(ep["episode_index"])
            writer.begin_episode(
                key, material=ep["material"], layout=ep["layout"], seed=int(ep.get("seed", -1))
            )
            for mask, state in zip(masks, states, strict=True):
                if mask.shape != writer_frame.image_shape:
                    raise InvalidInputError(
                        f"episode {ep['key']}: mask shape {mask.shape} does not match the "
                        f"dataset frame {writer_frame.image_shape}"
                    )
                # the mask was seen from p_cap's height: synthesise in that view's metres
                view = view_from_height(writer_frame, float(state[2]))
                try:
                    stroke = synthesise_sweep(mask, view, config)
                except NothingToClean:
                    skipped += 1
                    continue
                writer.add(mask, state, stroke.actions, frame=view)
                written += 1
            writer.end_episode(source=str(demo_root), source_key=ep["key"])
            if bar:
                bar.update(1)
    finally:
        writer.close()
        if bar:
            bar.close()
    return {"episodes": len(ds.episodes), "frames": written, "skipped_empty": skipped}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("demo_root", help="Push-Wiper demonstration dataset (pushwiper collect)")
    p.add_argument("out_root", help="folder of the PO dataset to write (resumed if present)")
    p.add_argument("--lane_spacing", type=float, default=SweepConfig.lane_spacing_m)
    p.add_argument("--no_progress", action="store_true")
    args = p.parse_args(argv)
    counts = build_po_dataset(
        args.demo_root,
        args.out_root,
        SweepConfig(lane_spacing_m=args.lane_spacing),
        progress=not args.no_progress,
    )
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    logger.info("%s", counts)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
