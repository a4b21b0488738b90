"""Benchmark the pymunk stain proxy; prints medians.

    python benchmarks/bench_sim.py [--repeats 5]

* one 16-waypoint stroke of ~3 s simulated time (a broadside push, ASPI-interpolated
  beforehand) with 500, 1000 and 2000 blob particles: wall and CPU time of
  ``execute_path`` and physics steps per second, for two layouts: a solid slab the
  sponge bulldozes completely (worst case: every particle is pushed and merged) and the
  same number of separate blobs scattered over the whole image (a speckled spill).
  Each is timed interleaved with its in-run baseline, a bare pymunk loop over the same
  bodies and substeps (the sponge's velocity set and Chipmunk's step called directly,
  no material rules), and printed with the ratio (CPU time, so load waits don't count);
* ``reset`` time of a complex layout;
* a 10-stroke episode (scripted inward pushes with a scrape after each, ASPI included);
* ``StainEnv.clone()`` against one stroke (``step``: push + scrape) from the same state,
  interleaved, for a complex layout and the 1000-particle slab (goal: clone <= 0.5 stroke).

Targets (issue 3): one stroke with 1000 particles <= 50 ms; a 10-stroke episode <= 1 s.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")


def particle_mask(n: int, shape=(480, 640), cell: int = 8) -> np.ndarray:
    """A solid rectangle of about ``n`` full blob cells, centred in the image."""
    cols = int(np.ceil(np.sqrt(n * 1.3)))
    rows = int(np.ceil(n / cols))
    m = np.zeros(shape, bool)
    h, w = rows * cell, cols * cell
    r0 = (shape[0] - h) // 2 // cell * cell
    c0 = (shape[1] - w) // 2 // cell * cell
    m[r0 : r0 + h, c0 : c0 + w] = True
    extra = rows * cols - n
    if extra > 0:  # trim the last row to exactly n cells
        m[r0 + h - cell : r0 + h, c0 + w - extra * cell : c0 + w] = False
    return m


def scattered_mask(n: int, shape=(480, 640), cell: int = 8, seed: int = 0) -> np.ndarray:
    """``n`` separate blob cells scattered over the whole image (a speckled spill)."""
    rng = np.random.default_rng(seed)
    rows, cols = shape[0] // cell, shape[1] // cell
    pick = rng.choice(rows * cols, size=n, replace=False)
    m = np.zeros(shape, bool)
    for k in pick.tolist():
        r, c = divmod(k, cols)
        m[r * cell + 1 : (r + 1) * cell - 1, c * cell + 1 : (c + 1) * cell - 1] = True
    return m


def stroke_path(duration_s: float = 3.0):
    from pushwiper.planar import PlanarPath
    from pushwiper.stroke import Stroke

    # 16 waypoints along x through the middle, sponge broadside (yaw pi/2)
    xs = np.linspace(-0.16, 0.0, 16)
    s = Stroke(np.column_stack((xs, np.zeros(16), np.full(16, np.pi / 2))))
    path = PlanarPath.from_stroke(s)
    return s, path


def substeps(env, path) -> list[tuple[float, float, float, float]]:
    """The ``(x, y, yaw, dt)`` physics substeps ``execute_path`` drives for ``path``
    (recorded from one run on ``env``'s freshly reset world)."""
    w = env.world
    calls: list[tuple[float, float, float, float]] = []
    step = w.step

    def recording(x: float, y: float, a: float, h: float) -> None:
        calls.append((x, y, a, h))
        step(x, y, a, h)

    w.step = recording  # an instance attribute shadows the method for this run only
    try:
        env.execute_path(path)
    finally:
        del w.step
    return calls


def bare_pymunk(env, path, steps: list[tuple[float, float, float, float]]) -> None:
    """The baseline: ``env``'s freshly reset bodies, the sponge added at the path's first
    pose, then per substep its velocity set and ``cpSpaceStep``: ``World.step`` without
    the material rules (no tick, no merge, no film)."""
    w = env.world
    x0, y0, a0 = float(path.xy[0, 0]), float(path.xy[0, 1]), float(path.yaw[0])
    w.space.add(w.sponge, w.sponge_shape)
    w.sponge.position = (x0, y0)
    w.sponge.angle = a0
    w.space.reindex_shapes_for_body(w.sponge)
    lib, body, ptr = w._lib, w.sponge._body, w._space_ptr
    for x, y, a, h in steps:
        lib.cpBodySetVelocity(body, ((x - x0) / h, (y - y0) / h))
        lib.cpBodySetAngularVelocity(body, (a - a0) / h)
        lib.cpSpaceStep(ptr, h)
        x0, y0, a0 = x, y, a


def bench_stroke(
    n: int, repeats: int, material: str, layout=particle_mask
) -> tuple[float, float, int, float, float, float]:
    """(wall s, steps/s, particles, path s, CPU s, baseline CPU s): medians over
    ``repeats`` interleaved pairs of (stroke, bare pymunk loop), each from a fresh reset."""
    from pushwiper.sim import StainEnv

    _, path = stroke_path()
    times, rates, cpu, base = [], [], [], []
    env = StainEnv()
    options = {"layout": layout(n), "material": material}
    env.reset(seed=0, options=options)
    count = env.world.n
    steps = substeps(env, path)
    for r in range(repeats):
        for which in ("stroke", "bare") if r % 2 == 0 else ("bare", "stroke"):
            env.reset(seed=0, options=options)
            t0, c0 = time.perf_counter(), time.process_time()
            if which == "stroke":
                rep = env.execute_path(path)
                dt = time.perf_counter() - t0
                cpu.append(time.process_time() - c0)
                times.append(dt)
                rates.append(rep["steps"] / dt)
            else:
                bare_pymunk(env, path, steps)
                base.append(time.process_time() - c0)
    return (
        statistics.median(times),
        statistics.median(rates),
        count,
        path.duration,
        statistics.median(cpu),
        statistics.median(base),
    )


class _TimedLib:
    """Chipmunk's ``lib`` with ``cpSpaceStep`` timed (CPU clock); the rest passes through."""

    def __init__(self, lib) -> None:
        self._lib = lib
        self.cpu_s = 0.0

    def __getattr__(self, name: str):
        return getattr(self._lib, name)

    def cpSpaceStep(self, space, dt: float) -> None:
        c0 = time.process_time()
        self._lib.cpSpaceStep(space, dt)
        self.cpu_s += time.process_time() - c0


def c_step_share(n: int, repeats: int, material: str, layout=particle_mask) -> tuple[float, float]:
    """(stroke CPU s, of which Chipmunk's step CPU s): medians; the world's own C step
    calls timed (a step that follows an add/remove goes through pymunk's ``Space.step``
    and is not counted: the first of the stroke)."""
    from pushwiper.sim import StainEnv

    _, path = stroke_path()
    env = StainEnv()
    total, c_step = [], []
    for _ in range(repeats):
        env.reset(seed=0, options={"layout": layout(n), "material": material})
        timed = _TimedLib(env.world._lib)
        env.world._lib = timed
        c0 = time.process_time()
        env.execute_path(path)
        total.append(time.process_time() - c0)
        c_step.append(timed.cpu_s)
    return statistics.median(total), statistics.median(c_step)


def bench_reset(repeats: int) -> float:
    from pushwiper.sim import StainEnv

    env = StainEnv()
    out = []
    for k in range(repeats):
        t0 = time.perf_counter()
        env.reset(seed=k, options={"layout": "complex", "material": "ketchup"})
        out.append(time.perf_counter() - t0)
    return statistics.median(out)


def bench_episode(repeats: int, material: str) -> tuple[float, float, int, float]:
    from pushwiper.commands.sim import inward_stroke
    from pushwiper.sim import StainEnv

    env = StainEnv()
    out, sim_t, blobs, cpu = [], [], 0, []
    for k in range(repeats):
        env.reset(seed=k, options={"layout": "complex", "material": material})
        blobs = env.world.n
        t0, c0 = time.perf_counter(), time.process_time()
        for j in range(10):
            obs = env.observation()
            if not obs.mask.any():
                break
            env.step(inward_stroke(obs.mask, obs.frame, j))
        out.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        sim_t.append(env.sim_time_s)
    return statistics.median(out), statistics.median(sim_t), blobs, statistics.median(cpu)


def bench_clone(repeats: int, material: str) -> list[tuple[str, int, float, float]]:
    """(label, particles, clone ms, stroke ms): medians of interleaved clone / step pairs."""
    from pushwiper.sim import StainEnv

    _, path = stroke_path()
    out = []
    for label, layout in (
        ("complex layout", "complex"),
        ("1000-particle slab", particle_mask(1000)),
    ):
        env = StainEnv()
        env.reset(seed=3, options={"layout": layout, "material": material})
        clone_t, step_t = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            twin = env.clone()
            clone_t.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            twin.step(path)  # the stroke a look-ahead planner would simulate in the copy
            step_t.append(time.perf_counter() - t0)
        out.append(
            (
                label,
                int(env.world.alive.sum()),
                1e3 * statistics.median(clone_t),
                1e3 * statistics.median(step_t),
            )
        )
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--material", default="ketchup")
    args = ap.parse_args(argv)
    from _timing import machine_line  # benchmarks/ is on sys.path as a script

    from pushwiper.sim import StainEnv

    print(machine_line())

    StainEnv().reset(seed=0)  # warm imports
    stroke_path()
    t0 = time.perf_counter()
    for _ in range(args.repeats):
        stroke_path()
    aspi_ms = (time.perf_counter() - t0) / args.repeats * 1e3
    print(f"ASPI interpolation of the 16-waypoint stroke: {aspi_ms:.1f} ms (mean)")
    for label, layout in (("solid slab, all pushed", particle_mask), ("scattered", scattered_mask)):
        for n in (500, 1000, 2000):
            wall, rate, count, dur, cpu, base = bench_stroke(n, args.repeats, args.material, layout)
            flag = "  (target <= 50 ms)" if n == 1000 else ""
            print(
                f"stroke {dur:.2f} s sim, {count} particles ({label}): median {wall * 1e3:.1f} ms "
                f"wall ({cpu * 1e3:.1f} ms CPU) = {cpu / base:.2f}x a bare pymunk loop "
                f"({base * 1e3:.1f} ms CPU), {rate:.0f} physics steps/s{flag}"
            )
    total, c_step = c_step_share(1000, args.repeats, args.material)
    print(
        f"  slab 1000, where the time goes: {total * 1e3:.1f} ms CPU, of which pymunk's C step "
        f"{c_step * 1e3:.1f} ms ({c_step / total:.0%}), material rules + driver "
        f"{(total - c_step) * 1e3:.1f} ms"
    )
    print(f"reset (complex layout): median {bench_reset(args.repeats) * 1e3:.1f} ms")
    wall, sim_t, blobs, cpu = bench_episode(max(3, args.repeats // 2), args.material)
    print(
        f"10-stroke episode (complex, {blobs} particles, {sim_t:.0f} s sim): median {wall:.2f} s "
        f"wall ({cpu:.2f} s CPU) (target <= 1 s)"
    )
    for label, n, c_ms, s_ms in bench_clone(max(5, args.repeats), args.material):
        print(
            f"clone ({label}, {n} particles): median {c_ms:.1f} ms vs one stroke {s_ms:.1f} ms "
            f"from the same state: ratio {c_ms / s_ms:.2f} (goal <= 0.5)"
        )
    print(f"load average during the run: {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
