"""Time per induced-transport evaluation against wake size, direct and treecode (issue 8).

The wake is a real one: the glider of models/glider.toml in a steady trimmed glide
(prescribed state, aerodynamics only), its free wake grown step by step with the
treecode to about 50,000 rings. At each checkpoint the snapshot's transport (the
velocity at every wake vertex from every bound and wake segment, the symmetric
flow's right halves as in a run) is timed with a cold cache, direct and treecode, in
the same process, and the treecode's error against direct is measured. Prints a table
and the fitted exponents (time ~ rings^p over the checkpoints from --fit-from rings),
the crossover that `auto` uses, and writes a log-log plot.

    .venv/bin/python bench/bench_wake_scaling.py                        # 1k-50k rings
    .venv/bin/python bench/bench_wake_scaling.py --max-rings 5000       # a quick look
"""
from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from flapcosim.aerodynamics import fast_wake, solver
from flapcosim.aerodynamics.vehicle import load_vehicle
from flapcosim.conventions import make_state

ROOT = Path(__file__).resolve().parents[1]
CHECKPOINTS = (1000, 2000, 3000, 5000, 10000, 20000, 50000)
TRIM = make_state(theta=np.radians([0.0, 2.1976, 0.0]), v=(9.63266, 0.0, 0.15665))  # glider_scenario.toml


def timed_transport(model: solver.AeroModel, snap: solver.AeroSnapshot, repeats: int) -> tuple[float, tuple]:
    """Best wall time of `repeats` cold-cache transport evaluations, and the result."""
    best, result = np.inf, None
    for _ in range(repeats):
        snap._cache.clear()
        start = time.perf_counter()
        result = solver.induced_transport(model, snap)
        best = min(best, time.perf_counter() - start)
    snap._cache.clear()
    return best, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--max-rings", type=int, default=50000)
    parser.add_argument("--checkpoints", help=f"comma-separated wake sizes [rings] (default {CHECKPOINTS})")
    parser.add_argument("--fit-from", type=int, default=5000, help="fit the exponents from this many rings up")
    parser.add_argument("--plot", default=str(ROOT / "docs" / "wake_scaling.png"))
    args = parser.parse_args()
    vehicle = load_vehicle(ROOT / "models" / "glider.toml")
    dt = 0.005
    grow = solver.build_aero_model(replace(vehicle, wake_method="treecode"), dt)
    models = {m: solver.build_aero_model(replace(vehicle, wake_method=m), dt) for m in ("direct", "treecode")}
    theta = vehicle.wake_opening_angle
    print(f"load average at start: {os.getloadavg()}; opening angle {theta}, leaf size {fast_wake.LEAF_SIZE}")
    snap, _ = solver.initial_snapshot(grow, TRIM)
    # warm the JIT of both paths on a small wake
    for _ in range(2):
        snap, _ = solver.step(grow, snap, TRIM)
    for model in models.values():
        timed_transport(model, snap, 1)
    rows = []
    print("| wake rings | steps | targets | segments | direct [ms] | treecode [ms] | direct / treecode | max error / RMS speed |")
    print("|---|---|---|---|---|---|---|---|")
    grow_start = time.perf_counter()
    checkpoints = tuple(int(c) for c in args.checkpoints.split(",")) if args.checkpoints else CHECKPOINTS
    for target in (c for c in checkpoints if c <= args.max_rings):
        while snap.wake_ring_count < target:
            snap, _ = solver.step(grow, snap, TRIM)
        t_tree, fast = timed_transport(models["treecode"], snap, 5)
        t_direct, exact = timed_transport(models["direct"], snap, 5 if target <= 10000 else 1)
        fast_flat = np.concatenate([v.reshape(-1, 3) for v in fast])
        exact_flat = np.concatenate([v.reshape(-1, 3) for v in exact])
        rms = np.sqrt(np.mean(np.sum(exact_flat**2, axis=1)))
        error = np.linalg.norm(fast_flat - exact_flat, axis=1).max() / rms
        targets = sum(p.shape[0] * p.shape[1] for p in snap.wake_points) // 2  # right halves
        segments = sum(2 * g.size + g.shape[0] + g.shape[1] for g in snap.wake_strengths)
        rows.append((snap.wake_ring_count, t_direct, t_tree))
        print(f"| {snap.wake_ring_count} | {snap.n} | {targets} | {segments} | {1e3 * t_direct:.1f} | {1e3 * t_tree:.1f} | "
              f"{t_direct / t_tree:.1f} | {error:.1e} |", flush=True)
    print(f"(growing the wake: {time.perf_counter() - grow_start:.0f} s; load average now {os.getloadavg()})")
    rings = np.array([r[0] for r in rows], float)
    direct = np.array([r[1] for r in rows])
    tree = np.array([r[2] for r in rows])
    fit = rings >= args.fit_from
    if fit.sum() >= 2:
        p_direct = np.polyfit(np.log(rings[fit]), np.log(direct[fit]), 1)[0]
        p_tree = np.polyfit(np.log(rings[fit]), np.log(tree[fit]), 1)[0]
        p_tree_all = np.polyfit(np.log(rings), np.log(tree), 1)[0]
        print(f"fitted exponents ({int(rings[fit][0])}-{int(rings[fit][-1])} rings): direct {p_direct:.2f}, "
              f"treecode {p_tree:.2f} (all checkpoints: treecode {p_tree_all:.2f})")
    faster = rings[direct > tree]
    print(f"the treecode is faster from {int(faster[0]) if faster.size else 'none'} rings on "
          f"(auto uses it from {fast_wake.AUTO_TREECODE_MIN_RINGS})")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.2))
    ax.loglog(rings, 1e3 * direct, "o-", label="direct Biot-Savart")
    ax.loglog(rings, 1e3 * tree, "s-", label=f"treecode (theta = {theta})")
    ref = rings / rings[0]
    ax.loglog(rings, 1e3 * direct[0] * ref**2, ":", color="grey", label="~ rings^2")
    ax.loglog(rings, 1e3 * tree[0] * ref, "--", color="grey", label="~ rings")
    ax.set_xlabel("wake rings")
    ax.set_ylabel("time per transport evaluation [ms]")
    ax.set_title("Glider wake: induced transport, 2 cores")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.plot, dpi=110)
    print(f"plot: {args.plot}")


if __name__ == "__main__":
    main()
