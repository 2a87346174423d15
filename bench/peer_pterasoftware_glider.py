"""Peer benchmark: pterasoftware 5.1.0's own free-flight glider (UVLM + MuJoCo).

Rebuilds the upstream example examples/free_flight_unsteady_ring_vortex_lattice_method_
solver_glider.py (not shipped in the 5.1.0 wheel or sdist) from bench/cases/
glider_peer.toml, runs it with a free wake for the case's step count (100 by default:
5 prescribed + 95 free), and prints the wall time, per-step time, panel count and the
strongly coupled sub-iteration counts per free step. The upstream example's saving,
drawing and animation calls are left out; they are not part of the solve.

Run it with the separate peer virtual environment, never the project's own one:

    bench/.peer-venv/bin/python bench/peer_pterasoftware_glider.py
"""

from __future__ import annotations

import time

_T_PROCESS0 = time.perf_counter()

import argparse  # noqa: E402
import json  # noqa: E402
import logging  # noqa: E402
import os  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import tomllib  # noqa: E402
from collections import Counter  # noqa: E402
from pathlib import Path  # noqa: E402

HERE = Path(__file__).resolve().parent
DEFAULT_CASE = HERE / "cases" / "glider_peer.toml"


def build_solver(ps, case: dict, steps: int):
    run, flight, mass, coupling = case["run"], case["flight"], case["mass"], case["coupling"]
    wings = []
    for w in case["wing"]:
        symmetric = bool(w["symmetric"])
        cs_type = "symmetric" if symmetric else None
        sections = [
            ps.geometry.wing_cross_section.WingCrossSection(
                airfoil=ps.geometry.airfoil.Airfoil(name=w["airfoil"], resample=True, n_points_per_side=400),
                num_spanwise_panels=int(w["ns_half"]),
                chord=float(w["chord_m"]),
                Lp_Wcsp_Lpp=(0.0, 0.0, 0.0),
                angles_Wcsp_to_Wcs_ixyz=(0.0, 0.0, 0.0),
                control_surface_symmetry_type=cs_type,
                control_surface_hinge_point=0.75,
                control_surface_deflection=0.0,
                spanwise_spacing=w.get("spanwise_spacing", "cosine"),
            ),
            ps.geometry.wing_cross_section.WingCrossSection(
                airfoil=ps.geometry.airfoil.Airfoil(name=w["airfoil"], resample=True, n_points_per_side=400),
                num_spanwise_panels=None,
                chord=float(w["chord_m"]),
                Lp_Wcsp_Lpp=(0.0, float(w["half_span_m"]), 0.0),
                angles_Wcsp_to_Wcs_ixyz=(0.0, 0.0, 0.0),
                control_surface_symmetry_type=cs_type,
                control_surface_hinge_point=0.75,
                control_surface_deflection=0.0,
                spanwise_spacing=None,
            ),
        ]
        wings.append(
            ps.geometry.wing.Wing(
                wing_cross_sections=sections,
                name=w["name"],
                Ler_Gs_Cgs=tuple(float(x) for x in w["Ler_m"]),
                angles_Gs_to_Wn_ixyz=tuple(float(x) for x in w["angles_deg"]),
                symmetric=symmetric,
                mirror_only=False,
                symmetryNormal_G=(0.0, 1.0, 0.0) if symmetric else None,
                symmetryPoint_G_Cg=(0.0, 0.0, 0.0) if symmetric else None,
                num_chordwise_panels=int(w["nc"]),
                chordwise_spacing=w.get("chordwise_spacing", "uniform"),
            )
        )
    airplane = ps.geometry.airplane.Airplane(
        wings=wings,
        name="Example Airplane",
        Cg_GP1_CgP1=tuple(float(x) for x in mass.get("cg_geometry_m", (0.0, 0.0, 0.0))),
        weight=float(mass["weight_N"]),
    )

    wing_movements = []
    for wing in airplane.wings:
        wing_movements.append(
            ps.movements.wing_movement.WingMovement(
                base_wing=wing,
                wing_cross_section_movements=[
                    ps.movements.wing_cross_section_movement.WingCrossSectionMovement(base_wing_cross_section=wcs)
                    for wcs in wing.wing_cross_sections
                ],
            )
        )
    airplane_movement = ps.movements.airplane_movement.AirplaneMovement(
        base_airplane=airplane, wing_movements=wing_movements
    )
    op = ps.operating_point.OperatingPoint(
        rho=float(flight["rho_kgpm3"]),
        vCg__E=float(flight["V_mps"]),
        alpha=float(flight["alpha_deg"]),
        beta=float(flight["beta_deg"]),
        angles_E_to_BP1_izyx=(0.0, float(flight["pitch_deg"]), 0.0),
        externalFX_W=0.0,
        nu=float(flight["nu_m2ps"]),
        g_E=(0.0, 0.0, float(flight["g_mps2"])),
        omegas_BP1__E=tuple(float(x) for x in flight.get("omega_body_dps", (0.0, 0.0, 0.0))),
    )
    op_movement = ps.movements.free_flight_operating_point_movement.FreeFlightOperatingPointMovement(
        base_operating_point=op
    )
    n_pres = int(run["prescribed_steps"])
    movement = ps.movements.free_flight_movement.FreeFlightMovement(
        airplane_movements=[airplane_movement],
        operating_point_movement=op_movement,
        delta_time=float(run["dt_s"]),
        prescribed_num_steps=n_pres,
        free_num_steps=steps - n_pres,
    )
    problem = ps.problems.FreeFlightUnsteadyProblem(
        movement=movement,
        mass=float(mass["mass_kg"]),
        I_BP1_CgP1=[[float(x) for x in row] for row in mass["inertia_body_kgm2"]],
        external_loads_fn=None,
        k_max=int(coupling.get("k_max", 20)),
        integrator=coupling.get("integrator", "RK4"),
    )
    return ps.free_flight_unsteady_ring_vortex_lattice_method.FreeFlightUnsteadyRingVortexLatticeMethodSolver(
        free_flight_unsteady_problem=problem
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", type=Path, default=DEFAULT_CASE)
    parser.add_argument("--steps", type=int, default=None, help="total steps (default from the case file)")
    parser.add_argument("--json", type=Path, default=None, help="also write the summary as JSON here")
    args = parser.parse_args(argv)

    with open(args.case, "rb") as fh:
        case = tomllib.load(fh)
    steps = args.steps or int(case["run"]["steps"])
    free_wake = case["run"].get("wake", "free") == "free"

    t_import0 = time.perf_counter()
    import numba
    import pterasoftware as ps
    import pterasoftware.free_flight_unsteady_ring_vortex_lattice_method as ffm
    from importlib.metadata import version

    t_import1 = time.perf_counter()

    # Count the strongly coupled sub-iterations: every sub-iteration makes exactly one
    # call to evaluate_trial_aero_loads(trial_op, step) (see
    # FreeFlightUnsteadyProblem._advance_strongly_coupled), so calls per step = the
    # number of aerodynamic evaluations of that step's fixed-point solve. The seed
    # ("loose") step before the loop reuses the already solved loads and is not a call.
    calls: Counter[int] = Counter()
    cls = ffm.FreeFlightUnsteadyRingVortexLatticeMethodSolver
    orig_eval = cls.evaluate_trial_aero_loads

    def counting_eval(self, trial_operating_point, step):
        calls[step] += 1
        return orig_eval(self, trial_operating_point, step)

    cls.evaluate_trial_aero_loads = counting_eval

    # Count the "reached the cap without converging" warnings too.
    class _CapCounter(logging.Handler):
        n = 0

        def emit(self, record):
            if "without converging" in record.getMessage():
                _CapCounter.n += 1

    logging.getLogger("pterasoftware").addHandler(_CapCounter(level=logging.WARNING))

    solver = build_solver(ps, case, steps)
    t_setup1 = time.perf_counter()
    cpu_solve0 = time.process_time()
    solver.run(prescribed_wake=not free_wake, calculate_streamlines=False, show_progress=False)
    t_solve1 = time.perf_counter()
    cpu_solve1 = time.process_time()
    load_1min = os.getloadavg()[0]

    problem = solver.unsteady_problem
    per_step = [calls[s] for s in sorted(calls)]
    airplane0 = problem.steady_problems[0].airplanes[0]
    ops = problem.movement.operating_point_movement.operating_points
    op0, opN = ops[0], ops[-1]
    last = problem.steady_problems[-1].airplanes[0]
    summary = {
        "solver": "pterasoftware FreeFlightUnsteadyRingVortexLatticeMethodSolver",
        "pterasoftware_version": version("pterasoftware"),
        "numba_version": numba.__version__,
        "numba_threading_layer": numba.threading_layer(),
        "numba_threads": numba.get_num_threads(),
        "case": str(args.case),
        "bound_panels": int(solver.num_panels),
        "panels_per_wing": {w.name: int(w.num_panels) for w in airplane0.wings},
        "wake": "free" if free_wake else "prescribed",
        "steps": int(solver.num_steps),
        "prescribed_steps": int(problem.movement.prescribed_num_steps),
        "free_steps": int(problem.movement.free_num_steps),
        "dt_s": float(problem.delta_time),
        "final_wake_rings": int(solver.list_num_wake_vortices[-1]),
        "subiter_steps_counted": len(per_step),
        "subiter_total_aero_evals": sum(per_step),
        "subiter_per_step_min": min(per_step) if per_step else None,
        "subiter_per_step_mean": statistics.fmean(per_step) if per_step else None,
        "subiter_per_step_max": max(per_step) if per_step else None,
        "subiter_histogram": dict(sorted(Counter(per_step).items())),
        "subiter_cap_hits": _CapCounter.n,
        "k_max": int(problem.k_max),
        "final_V_mps": float(opN.vCg__E),
        "final_alpha_deg": float(opN.alpha),
        "final_CgP1_E_Eo_m": [round(float(x), 4) for x in opN.CgP1_E_Eo],
        "initial_CgP1_E_Eo_m": [round(float(x), 4) for x in op0.CgP1_E_Eo],
        "final_step_CL": -float(last.forceCoefficients_W[2]) if last.forceCoefficients_W is not None else None,
        "s_ref_m2": float(airplane0.s_ref),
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
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(summary, indent=2) + "\n")
    width = max(len(k) for k in summary)
    for k, v in summary.items():
        if isinstance(v, float):
            v = f"{v:.6g}"
        print(f"{k:<{width}}  {v}")
    print("subiter_per_step", " ".join(str(n) for n in per_step))
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
