"""Benchmark: the UVLM core on the shared prescribed-motion flapping case.

A flat rectangular AR-8 wing (bench/cases/flapping_ar8.toml) flapping about its root
chords, free wake, 3 flap periods (240 steps), at 4x8, 8x16 and 12x24 panels (chord x
full span). Prints per-step wall time with the numba JIT compile timed separately,
the wake size at the end and the final CL. With --peer, runs pterasoftware 5.1.0 on the
same case in the same run (from the separate venv bench/.peer-venv, see
bench/run_peer_benchmarks.sh) and prints the ratio.

    .venv/bin/python bench/bench_uvlm.py [--mesh 8x16 ...] [--peer]
"""
from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
import tomllib
from pathlib import Path

HERE = Path(__file__).resolve().parent
CASE = HERE / "cases" / "flapping_ar8.toml"
PEER_PYTHON = HERE / ".peer-venv" / "bin" / "python"


def vehicle_for(case: dict, chordwise: int, spanwise_full: int):
    from flapcosim.aerodynamics.vehicle import parse_vehicle

    geo, flight, motion = case["geometry"], case["flight"], case["motion"]
    chord, half_span = float(geo["chord_m"]), 0.5 * float(geo["span_m"])
    return parse_vehicle(
        {
            "name": "bench AR8 flapper",
            "mass": {"mass": 1.0, "inertia": [[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]},
            "atmosphere": {"density": flight["rho_kgpm3"], "kinematic_viscosity": flight["nu_m2ps"]},
            "wake": {"model": case["wake"]["model"]},
            "wing": [
                {
                    "mirror": True,
                    "chordwise_panels": chordwise,
                    "spanwise_panels": spanwise_full // 2,
                    "section": [
                        {"leading_edge": [0.0, 0.0, 0.0], "chord": chord},
                        {"leading_edge": [0.0, half_span, 0.0], "chord": chord},
                    ],
                    "kinematics": {
                        "flap": {"amplitude": motion["amplitude_deg"], "frequency": motion["frequency_hz"]}
                    },
                }
            ],
        }
    )


def run_case(case: dict, chordwise: int, spanwise_full: int, exploit_symmetry: bool = True) -> dict:
    import numpy as np

    from flapcosim import conventions
    from flapcosim.aerodynamics import solver

    flight, timing = case["flight"], case["time"]
    dt, steps = float(timing["dt_s"]), int(timing["steps"])
    model = solver.build_aero_model(vehicle_for(case, chordwise, spanwise_full), dt, exploit_symmetry=exploit_symmetry)
    alpha = math.radians(float(flight["alpha_deg"]))
    speed = float(flight["V_mps"])
    x = conventions.make_state(theta=(0.0, alpha, 0.0), v=(speed, 0.0, 0.0))
    start = time.perf_counter()
    snap, load = solver.initial_snapshot(model, x)
    cl = [load.coefficients["CL"]]
    for _ in range(steps - 1):
        x = x.copy()
        x[0:3] += dt * x[6:9]
        snap, load = solver.step(model, snap, x)
        cl.append(load.coefficients["CL"])
    wall = time.perf_counter() - start
    period_steps = int(round(1.0 / (float(case["motion"]["frequency_hz"]) * dt)))
    return {
        "mesh": f"{chordwise}x{spanwise_full}",
        "panels": model.panel_count,
        "steps": steps,
        "symmetric": snap.symmetric,
        "solve_s": wall,
        "per_step_ms": 1e3 * wall / steps,
        "wake_rings_end": snap.wake_ring_count,
        "cl_final": cl[-1],
        "cl_mean_last_period": float(np.mean(cl[-period_steps:])),
    }


def jit_warmup() -> float:
    """Compile (or load from the on-disk cache) every kernel on a tiny case."""
    start = time.perf_counter()
    case = tomllib.loads(CASE.read_text())
    small = dict(case, time={"dt_s": case["time"]["dt_s"], "steps": 3})
    run_case(small, 1, 2)
    return time.perf_counter() - start


def run_peer(mesh: str) -> dict | None:
    if not PEER_PYTHON.exists():
        print(f"peer venv {PEER_PYTHON} missing: run bench/run_peer_benchmarks.sh first", file=sys.stderr)
        return None
    out = HERE / "out" / f"peer_inline_{mesh}.json"
    out.parent.mkdir(exist_ok=True)
    subprocess.run(
        [str(PEER_PYTHON), str(HERE / "peer_pterasoftware_flapping.py"), "--mesh", mesh, "--json", str(out)],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    return json.loads(out.read_text())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--mesh", nargs="*", default=["4x8", "8x16", "12x24"])
    parser.add_argument("--peer", action="store_true", help="also run pterasoftware 5.1.0 (8x16 only)")
    parser.add_argument(
        "--no-symmetry", action="store_true", help="compute both halves (the general path) instead of mirroring"
    )
    args = parser.parse_args()
    case = tomllib.loads(CASE.read_text())
    jit_s = jit_warmup()
    print(f"numba JIT / cache load (tiny case, excluded below): {jit_s:.2f} s")
    print("path:", "general (both halves computed)" if args.no_symmetry else "mirror-symmetric flow on the right halves")
    print(f"{'mesh':>6} {'panels':>6} {'steps':>5} {'solve [s]':>9} {'per step [ms]':>13} {'wake rings':>10} {'CL end':>8}")
    results = {}
    for mesh in args.mesh:
        nc, ns = (int(v) for v in mesh.split("x"))
        r = run_case(case, nc, ns, exploit_symmetry=not args.no_symmetry)
        results[mesh] = r
        print(
            f"{r['mesh']:>6} {r['panels']:>6} {r['steps']:>5} {r['solve_s']:>9.2f} {r['per_step_ms']:>13.2f}"
            f" {r['wake_rings_end']:>10} {r['cl_final']:>8.4f}"
        )
    if args.peer and "8x16" in results:
        peer = run_peer("8x16")
        if peer is not None:
            peer_s = float(peer.get("solve_s", peer.get("run_s", float("nan"))))
            ours = results["8x16"]["solve_s"]
            print(f"pterasoftware 5.1.0, 8x16, same run: solve {peer_s:.2f} s; flapcosim {ours:.2f} s; speed-up {peer_s / ours:.1f}x")
            print(f"  peer wake rings {peer.get('wake_rings_end', peer.get('final_wake_rings'))}, peer CL end {peer.get('cl_final', peer.get('final_CL'))}")


if __name__ == "__main__":
    main()
