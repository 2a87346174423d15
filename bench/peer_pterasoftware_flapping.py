"""Peer benchmark: pterasoftware 5.1.0 on the shared prescribed-motion flapping case.

Runs a flat rectangular AR-8 wing flapping symmetrically about its root chords with a
FREE wake, using the flight condition in bench/cases/flapping_ar8.toml, and prints the
figures the comparison needs (wall times, steps, panels, final wake ring count, final
and cycle-averaged CL).

This script must be run with the separate peer virtual environment, never the
project's own one (pterasoftware is not a dependency of flapcosim):

    bench/.peer-venv/bin/python bench/peer_pterasoftware_flapping.py --mesh 8x16

See bench/PEER_RESULTS.md for how the environment was made and the measured figures.
"""

from __future__ import annotations

import time

_T_PROCESS0 = time.perf_counter()

import argparse  # noqa: E402
import csv  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import os  # noqa: E402
import sys  # noqa: E402
import tomllib  # noqa: E402
from pathlib import Path  # noqa: E402

HERE = Path(__file__).resolve().parent
DEFAULT_CASE = HERE / "cases" / "flapping_ar8.toml"


def parse_mesh(text: str) -> tuple[int, int]:
    try:
        nc_s, ns_s = text.lower().split("x")
        nc, ns = int(nc_s), int(ns_s)
    except ValueError as exc:  # pragma: no cover - argument error path
        raise argparse.ArgumentTypeError(f"mesh must look like 8x16, got {text!r}") from exc
    if nc < 1 or ns < 2 or ns % 2:
        raise argparse.ArgumentTypeError("need Nc >= 1 and an even Ns >= 2 (Ns is full span)")
    return nc, ns


def build_solver(ps, case: dict, nc: int, ns: int, steps: int):
    """Builds the pterasoftware UnsteadyRingVortexLatticeMethodSolver for the case."""
    geo, flight, motion, timing, mesh = (
        case["geometry"],
        case["flight"],
        case["motion"],
        case["time"],
        case["mesh"],
    )
    chord = float(geo["chord_m"])
    half_span = 0.5 * float(geo["span_m"])
    y0 = float(geo.get("root_offset_m", 1.0e-5))
    ns_half = ns // 2

    def cross_sections():
        return [
            ps.geometry.wing_cross_section.WingCrossSection(
                airfoil=ps.geometry.airfoil.Airfoil(name="naca0012"),
                num_spanwise_panels=ns_half,
                chord=chord,
                Lp_Wcsp_Lpp=(0.0, 0.0, 0.0),
                control_surface_symmetry_type="symmetric",
                spanwise_spacing=mesh.get("spanwise_spacing", "uniform"),
            ),
            ps.geometry.wing_cross_section.WingCrossSection(
                airfoil=ps.geometry.airfoil.Airfoil(name="naca0012"),
                num_spanwise_panels=None,
                chord=chord,
                Lp_Wcsp_Lpp=(0.0, half_span, 0.0),
                control_surface_symmetry_type="symmetric",
                spanwise_spacing=None,
            ),
        ]

    # Type 5 symmetry (symmetric=True, symmetry plane y=0 not through the wing's own
    # root): the Airplane splits this into two Wings, the right half and its mirror,
    # so each half can rotate (flap) about its own root chord line.
    airplane = ps.geometry.airplane.Airplane(
        wings=[
            ps.geometry.wing.Wing(
                wing_cross_sections=cross_sections(),
                name="AR8 wing",
                Ler_Gs_Cgs=(0.0, y0, 0.0),
                angles_Gs_to_Wn_ixyz=(0.0, 0.0, 0.0),
                symmetric=True,
                mirror_only=False,
                symmetryNormal_G=(0.0, 1.0, 0.0),
                symmetryPoint_G_Cg=(0.0, 0.0, 0.0),
                num_chordwise_panels=nc,
                chordwise_spacing=mesh.get("chordwise_spacing", "uniform"),
            )
        ],
        name="flapping_ar8",
        Cg_GP1_CgP1=(0.0, 0.0, 0.0),
        # NOTE: pterasoftware 5.1.0 takes s_ref/c_ref/b_ref from the FIRST Wing, which
        # after the type-5 split is only the right half (s_ref = c*b/2), and the
        # per-step Airplanes that the movement regenerates drop any user-given
        # references. Its own coefficients are therefore twice the full-wing ones; this
        # script recomputes CL and CDi from the forces with the full planform area.
    )
    assert len(airplane.wings) == 2, "expected type-5 symmetry to split the wing in two"

    amp = float(motion["amplitude_deg"])
    # pterasoftware requires a zero period for a zero amplitude (a static check case).
    period = 1.0 / float(motion["frequency_hz"]) if amp != 0.0 else 0.0
    wing_movements = []
    for wing in airplane.wings:
        wcs_movements = [
            ps.movements.wing_cross_section_movement.WingCrossSectionMovement(
                base_wing_cross_section=wcs
            )
            for wcs in wing.wing_cross_sections
        ]
        wing_movements.append(
            ps.movements.wing_movement.WingMovement(
                base_wing=wing,
                wing_cross_section_movements=wcs_movements,
                ampAngles_Gs_to_Wn_ixyz=(amp, 0.0, 0.0),
                periodAngles_Gs_to_Wn_ixyz=(period, 0.0, 0.0),
                spacingAngles_Gs_to_Wn_ixyz=("sine", "sine", "sine"),
                phaseAngles_Gs_to_Wn_ixyz=(0.0, 0.0, 0.0),
            )
        )
    airplane_movement = ps.movements.airplane_movement.AirplaneMovement(
        base_airplane=airplane, wing_movements=wing_movements
    )
    op = ps.operating_point.OperatingPoint(
        rho=float(flight.get("rho_kgpm3", 1.225)),
        vCg__E=float(flight["V_mps"]),
        alpha=float(flight["alpha_deg"]),
        beta=0.0,
        externalFX_W=0.0,
        nu=float(flight.get("nu_m2ps", 15.06e-6)),
    )
    op_movement = ps.movements.operating_point_movement.OperatingPointMovement(
        base_operating_point=op
    )
    max_rows = int(case.get("wake", {}).get("max_wake_rows", 0)) or None
    movement = ps.movements.movement.Movement(
        airplane_movements=[airplane_movement],
        operating_point_movement=op_movement,
        delta_time=float(timing["dt_s"]),
        num_steps=steps,
        max_wake_rows=max_rows,
    )
    problem = ps.problems.UnsteadyProblem(movement=movement, only_final_results=False)
    solver = ps.unsteady_ring_vortex_lattice_method.UnsteadyRingVortexLatticeMethodSolver(
        unsteady_problem=problem
    )
    return solver


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", type=Path, default=DEFAULT_CASE)
    parser.add_argument("--mesh", default=None, help="NcxNs, Ns across the full span (default from the case file)")
    parser.add_argument("--steps", type=int, default=None, help="override the step count (smoke tests only)")
    parser.add_argument("--prescribed-wake", action="store_true", help="use pterasoftware's prescribed wake instead (not the benchmark)")
    parser.add_argument("--csv", type=Path, default=None, help="write the per-step load history here (default bench/out/)")
    parser.add_argument("--json", type=Path, default=None, help="also write the summary as JSON here")
    args = parser.parse_args(argv)

    with open(args.case, "rb") as fh:
        case = tomllib.load(fh)
    mesh_text = args.mesh or case["mesh"]["default"]
    nc, ns = parse_mesh(mesh_text)
    steps = args.steps or int(case["time"]["steps"])
    free_wake = not args.prescribed_wake and case.get("wake", {}).get("model", "free") == "free"

    t_import0 = time.perf_counter()
    import numba
    import pterasoftware as ps
    import pterasoftware.unsteady_ring_vortex_lattice_method  # noqa: F401  (lazy module)
    from importlib.metadata import version

    t_import1 = time.perf_counter()

    solver = build_solver(ps, case, nc, ns, steps)
    t_setup1 = time.perf_counter()
    cpu_solve0 = time.process_time()

    solver.run(prescribed_wake=not free_wake, calculate_streamlines=False, show_progress=False)
    t_solve1 = time.perf_counter()
    cpu_solve1 = time.process_time()
    load_1min = os.getloadavg()[0]

    problem = solver.unsteady_problem
    chord = float(case["geometry"]["chord_m"])
    V = float(case["flight"]["V_mps"])
    f = float(case["motion"]["frequency_hz"])
    airplane0 = problem.steady_problems[0].airplanes[0]
    rho = float(case["flight"].get("rho_kgpm3", 1.225))
    s_full = chord * float(case["geometry"]["span_m"])
    q_s = 0.5 * rho * V * V * s_full
    history = []
    for step, sp in enumerate(problem.steady_problems):
        a = sp.airplanes[0]
        if a.forceCoefficients_W is None:
            continue
        c = a.forceCoefficients_W
        history.append(
            {
                "step": step,
                "t_s": step * problem.delta_time,
                "CL": -float(a.forces_W[2]) / q_s,
                "CDi": -float(a.forces_W[0]) / q_s,
                "CY": float(a.forces_W[1]) / q_s,
                "L_N": -float(a.forces_W[2]),
                "D_N": -float(a.forces_W[0]),
                "CL_ptera_sref": -float(c[2]),
            }
        )
    # Mean over the last flap period (pterasoftware's first_averaging_step onwards),
    # recomputed from the forces with the full-wing area.
    last = [h for h in history if h["step"] >= problem.first_averaging_step] or history[-1:]
    mean_CL = sum(h["CL"] for h in last) / len(last)
    mean_CDi = sum(h["CDi"] for h in last) / len(last)
    n_wake_final = int(solver.list_num_wake_vortices[-1])

    summary = {
        "solver": "pterasoftware",
        "pterasoftware_version": version("pterasoftware"),
        "numba_version": numba.__version__,
        "numba_threading_layer": numba.threading_layer(),
        "numba_threads": numba.get_num_threads(),
        "case": str(args.case),
        "mesh": f"{nc}x{ns}",
        "bound_panels": int(solver.num_panels),
        "wings": len(airplane0.wings),
        "panels_per_wing": [int(w.num_panels) for w in airplane0.wings],
        "wake": "free" if free_wake else "prescribed",
        "steps": int(solver.num_steps),
        "dt_s": float(problem.delta_time),
        "reduced_frequency_k": math.pi * f * chord / V,
        "final_wake_rings": n_wake_final,
        "final_wake_rows_per_wing": n_wake_final // ns,
        "coefficient_area_m2": s_full,
        "ptera_own_s_ref_m2": float(airplane0.s_ref),
        "final_step_CL": history[-1]["CL"] if history else None,
        "final_step_CDi": history[-1]["CDi"] if history else None,
        "final_step_lift_N": history[-1]["L_N"] if history else None,
        "final_step_CL_ptera_own_sref": history[-1]["CL_ptera_sref"] if history else None,
        "last_cycle_mean_CL": mean_CL,
        "last_cycle_mean_CDi": mean_CDi,
        "first_averaging_step": int(problem.first_averaging_step),
        "wall_import_s": t_import1 - t_import0,
        "wall_setup_s": t_setup1 - t_import1,
        "wall_solve_s": t_solve1 - t_setup1,
        "wall_solve_per_step_s": (t_solve1 - t_setup1) / max(1, solver.num_steps),
        "wall_total_in_process_s": t_solve1 - _T_PROCESS0,
        # CPU seconds of this process during the solve, all threads (numba may use 2):
        # less sensitive than wall time to other jobs sharing the 2 cores.
        "cpu_solve_s": cpu_solve1 - cpu_solve0,
        "loadavg_1min_at_end": load_1min,
    }

    # Aliases under the key names bench/bench_uvlm.py reads from a peer summary.
    summary["solve_s"] = summary["wall_solve_s"]
    summary["wake_rings_end"] = summary["final_wake_rings"]
    summary["cl_final"] = summary["final_step_CL"]
    summary["cl_mean_last_period"] = summary["last_cycle_mean_CL"]

    csv_path = args.csv or (HERE / "out" / f"peer_flapping_{nc}x{ns}.csv")
    csv_path.parent.mkdir(parents=True, exist_ok=True)
    with open(csv_path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(history[0].keys()))
        writer.writeheader()
        writer.writerows(history)
    summary["history_csv"] = str(csv_path)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(summary, indent=2) + "\n")

    width = max(len(k) for k in summary)
    for k, v in summary.items():
        if isinstance(v, float):
            v = f"{v:.6g}"
        print(f"{k:<{width}}  {v}")
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
