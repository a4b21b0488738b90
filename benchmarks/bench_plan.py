"""Benchmark ``plan_stroke``: latency (1 and 8 samples), size, memory, vs reference DP size.

Run:  python benchmarks/bench_plan.py [--checkpoint DIR] [--repeats 30] [--threads 1]

Prints medians [ms] of wall time and of process CPU time for the shipped policy and,
in the same run, for a network of the reference Diffusion Policy size (U-Net down_dims
256/512/1024, ResNet18-sized mask encoder; random weights, same 10 DDIM steps) and
their ratio.  Peak memory: tracemalloc (Python allocations) and ru_maxrss (process).
"""

from __future__ import annotations

import argparse
import resource
import statistics
import time
import tracemalloc
from pathlib import Path

import numpy as np


def _mask() -> np.ndarray:
    import cv2

    img = np.zeros((480, 640), np.uint8)
    cv2.circle(img, (220, 200), 50, 1, -1)
    cv2.circle(img, (420, 300), 35, 1, -1)
    cv2.rectangle(img, (300, 100), (340, 160), 1, -1)
    return img > 0


def _time(fn, repeats: int) -> tuple[float, float]:
    fn()  # warm-up (tracing, caches)
    wall, cpu = [], []
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    return statistics.median(wall) * 1e3, statistics.median(cpu) * 1e3


def _resnet18_encoder(out_dim: int = 64):
    """ResNet18-sized image encoder (11.2 M params, GroupNorm, spatial softmax head)."""
    import torch
    from torch import nn

    from pushwiper.policy.model import SpatialSoftmax

    def block(cin, cout, stride):
        down = None
        if stride != 1 or cin != cout:
            down = nn.Sequential(
                nn.Conv2d(cin, cout, 1, stride, bias=False), nn.GroupNorm(cout // 16, cout)
            )

        class Basic(nn.Module):
            def __init__(self):
                super().__init__()
                self.c1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
                self.n1 = nn.GroupNorm(cout // 16, cout)
                self.c2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
                self.n2 = nn.GroupNorm(cout // 16, cout)
                self.down = down

            def forward(self, x):
                y = torch.relu(self.n1(self.c1(x)))
                y = self.n2(self.c2(y))
                return torch.relu(y + (self.down(x) if self.down is not None else x))

        return Basic()

    layers = [
        nn.Conv2d(1, 64, 7, 2, 3, bias=False),
        nn.GroupNorm(4, 64),
        nn.ReLU(),
        nn.MaxPool2d(3, 2, 1),
    ]
    cin = 64
    for cout, stride in ((64, 1), (128, 2), (256, 2), (512, 2)):
        layers += [block(cin, cout, stride), block(cout, cout, 1)]
        cin = cout
    trunk = nn.Sequential(*layers)

    class Enc(nn.Module):
        def __init__(self):
            super().__init__()
            self.trunk = trunk
            self.ss = SpatialSoftmax(512, 32, 3, 3)
            self.head = nn.Linear(64, out_dim)

        def forward(self, x):
            return self.head(self.ss(self.trunk(x)))

    return Enc()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", default=None, help="checkpoint dir (default: shipped)")
    p.add_argument("--repeats", type=int, default=30)
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    args = p.parse_args()

    import torch

    torch.set_num_threads(args.threads)
    from pushwiper.policy.checkpoint import WEIGHTS_NAME
    from pushwiper.policy.config import PolicyConfig
    from pushwiper.policy.ddim import DDIM
    from pushwiper.policy.model import DiffusionPolicyNet, parameter_count
    from pushwiper.policy.planner import Planner, plan_stroke

    mask = _mask()
    t0 = time.perf_counter()
    planner = Planner(args.checkpoint, seed=0)
    plan_stroke(mask, policy=planner, seed=0)
    load_and_first = time.perf_counter() - t0
    res = {}
    for k in (1, 8):
        res[k] = _time(lambda k=k: plan_stroke(mask, policy=planner, num_samples=k), args.repeats)
    # peak memory of planning, measured apart (tracemalloc slows Python down)
    tracemalloc.start()
    for k in (1, 8):
        plan_stroke(mask, policy=planner, num_samples=k)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    n_params = parameter_count(planner.model)
    size = (Path(planner.checkpoint_dir) / WEIGHTS_NAME).stat().st_size

    # reference Diffusion Policy size, same DDIM loop (encoder once, 10 U-Net steps)
    ref_cfg = PolicyConfig(down_dims=(256, 512, 1024), diffusion_step_embed_dim=128)
    ref = DiffusionPolicyNet(ref_cfg).eval()
    ref.encoder = _resnet18_encoder(ref_cfg.obs_feature_dim).eval()
    ddim = DDIM()
    m96 = torch.as_tensor(mask[::5, ::6][:96, :96], dtype=torch.float32)[None, None]

    def ref_plan(k: int) -> None:
        with torch.inference_mode():
            cond = ref.encode(m96, torch.zeros(1, 7)).expand(k, -1)
            x = torch.randn(k, 16, 3)
            ddim.sample(lambda xt, t: ref.denoise(xt, torch.full((k,), t), cond), x)

    ref_res = {k: _time(lambda k=k: ref_plan(k), max(5, args.repeats // 3)) for k in (1, 8)}
    ref_params = parameter_count(ref)

    print(f"checkpoint: {planner.checkpoint_dir}")
    print(f"torch threads: {torch.get_num_threads()}, repeats: {args.repeats}")
    print(f"load + first plan: {load_and_first * 1e3:.0f} ms")
    for k in (1, 8):
        w, c = res[k]
        print(f"plan_stroke num_samples={k}: median {w:.1f} ms wall, {c:.1f} ms CPU")
    print(f"parameters: {n_params:,} ({size / 1e6:.2f} MB model.safetensors)")
    print(
        f"peak Python memory (tracemalloc): {peak / 1e6:.1f} MB; "
        f"process max RSS: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3:.0f} MB"
    )
    print(f"reference DP size: {ref_params:,} parameters ({ref_params * 4 / 1e6:.0f} MB float32)")
    for k in (1, 8):
        w, c = ref_res[k]
        print(
            f"reference num_samples={k}: median {w:.1f} ms wall, {c:.1f} ms CPU; "
            f"speed ratio {w / res[k][0]:.1f}x wall, {c / res[k][1]:.1f}x CPU"
        )


if __name__ == "__main__":
    main()
