"""The `flapcosim` command: run a scenario, re-plot a results folder.

    flapcosim run [SCENARIO] [--out DIR] [--quiet] [--structure KIND_OR_PATH]
                  [--aero fmu|in_process] [--mode strong|loose] [--aero-fmu PATH]
                  [--accelerator aitken|constant|iqn-ils]
                  [--fmu-dir DIR] [--duration S] [--no-plots] [--log-level LEVEL]
    flapcosim plot RESULTS_DIR

After a run that loaded FMUs the process ends with os._exit(status), once every file
is flushed and closed: pythonfmu's export library can abort during normal
interpreter teardown (fmi-and-pythonfmu note).
"""
from __future__ import annotations

import argparse
import logging
import os
import sys
import time
import traceback
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Sequence

from .assembly import FMU_DIR_ENV, REPOSITORY_ROOT, Assembly, assemble
from .coupling import ACCELERATORS, SubIterationCapWarning
from .progress import ProgressBar
from .results import ResultsWriter, StepStatistics, write_summary
from .scenario import Scenario, ScenarioError, load_scenario
from .simulation import run_coupled

DEFAULT_SCENARIO = "default_flapper.toml"
EXIT_OK, EXIT_ERROR, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130

LOGGER = logging.getLogger("flapcosim_runner")


def default_scenario_path() -> Path:
    for folder in (Path.cwd() / "models", REPOSITORY_ROOT / "models"):
        candidate = folder / DEFAULT_SCENARIO
        if candidate.is_file():
            return candidate
    return Path.cwd() / "models" / DEFAULT_SCENARIO


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="flapcosim", description="Strongly coupled UVLM + rigid-body free-flight co-simulation")
    commands = parser.add_subparsers(dest="command", required=True)

    run = commands.add_parser("run", help="run a scenario file (default: models/default_flapper.toml)")
    run.add_argument("scenario", nargs="?", help="scenario TOML file")
    run.add_argument("--out", help="results folder (default: the scenario's output, else results/<name>)")
    run.add_argument("--quiet", action="store_true", help="no progress bar, no final report")
    run.add_argument("--structure", help="mujoco | mujoco_fmu | c_fmu | gimbal_fmu | path/to/structural.fmu")
    run.add_argument("--aero", choices=("fmu", "in_process"), help="aerodynamics as the FMU or in process")
    run.add_argument("--aero-fmu", help="path to the aerodynamics FMU (implies --aero fmu)")
    run.add_argument("--mode", choices=("strong", "loose"), help="coupling mode")
    run.add_argument("--accelerator", choices=ACCELERATORS, help="sub-iteration accelerator (docs/coupling_accelerators.md)")
    run.add_argument("--duration", type=float, help="simulated time [s], overrides the scenario")
    run.add_argument("--fmu-dir", help=f"folder to look for FMUs in first (also ${FMU_DIR_ENV})")
    run.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    run.add_argument("--log-level", default="WARNING", type=str.upper, choices=("DEBUG", "INFO", "WARNING", "ERROR"),
                     help="logging level (DEBUG logs |D r| and lambda of every sub-iteration)")

    plot = commands.add_parser("plot", help="(re)draw the PNG plots of a results folder")
    plot.add_argument("results_dir")
    return parser


def _apply_overrides(scenario: Scenario, args: argparse.Namespace) -> Scenario:
    aero = args.aero
    if args.aero_fmu:
        if aero == "in_process":
            raise ScenarioError("command line: --aero-fmu contradicts --aero in_process")
        aero = "fmu"
    scenario = scenario.with_overrides(
        mode=args.mode, structure=args.structure, accelerator=args.accelerator, aero=aero, output=args.out
    )
    if args.aero_fmu:
        path = Path(args.aero_fmu).resolve()
        if not path.is_file():
            raise ScenarioError(f"command line: --aero-fmu = {args.aero_fmu!r}: no such file")
        scenario = replace(scenario, aero=replace(scenario.aero, fmu=path))
    if args.duration is not None:
        steps = args.duration / scenario.dt
        if not (args.duration > 0 and abs(steps - round(steps)) <= 1e-6 * steps):
            raise ScenarioError(f"command line: --duration = {args.duration!r} is not a positive whole number of steps of dt = {scenario.dt!r}")
        scenario = replace(scenario, duration=float(args.duration))
    return scenario


def execute(scenario: Scenario, quiet: bool = False, plots: bool = True, stream=None) -> tuple[int, bool]:
    """Run a scenario end to end, writing results; returns (exit status, whether FMUs were loaded)."""
    stream = stream if stream is not None else sys.stderr
    out_dir = scenario.output_dir()
    try:
        writer = ResultsWriter(out_dir)
    except OSError as exc:
        stream.write(f"error: cannot write results to {out_dir}: {exc}\n")
        return EXIT_ERROR, False
    statistics = StepStatistics()
    progress = ProgressBar(scenario.n_steps, stream=stream)
    observers = [writer, statistics] if quiet else [writer, statistics, progress]
    status, message = "error", "the run did not start"
    assembly: Assembly | None = None
    outcome = None
    started = time.perf_counter()

    def show_warning(message, category, filename, lineno, file=None, line=None) -> None:
        text = f"warning: {message}"
        if quiet:
            LOGGER.warning("%s", message)
        else:
            progress.interject(text)

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always", SubIterationCapWarning)
            warnings.showwarning = show_warning
            assembly = assemble(scenario)
            outcome = run_coupled(
                assembly.aero, assembly.structure, scenario.initial_state(), scenario.dt, scenario.n_steps,
                scenario.coupling, observers=observers, keep_records=False,
            )
        status, message = outcome.status, outcome.message
        if outcome.error is not None and not isinstance(outcome.error, ValueError):
            LOGGER.debug("run error", exc_info=outcome.error)
    except KeyboardInterrupt:
        status, message = "interrupted", "interrupted by the user before the first step"
    except Exception as exc:  # reported in the summary and on stderr, never as a bare traceback
        status, message = "error", f"{type(exc).__name__}: {exc}"
        LOGGER.debug("setup error\n%s", traceback.format_exc())
    finally:
        writer.close()
        progress.finish()
        payload = {
            "status": status,
            "message": message,
            "scenario": scenario.describe(),
            "components": assembly.describe() if assembly is not None else None,
            "steps_requested": scenario.n_steps,
            "steps_done": statistics.steps,
            "wall_time_s": time.perf_counter() - started,
            "init_time_s": outcome.init_time_s if outcome is not None else None,
            "D_weights": outcome.weights if outcome is not None else None,
            **statistics.as_dict(),
        }
        write_summary(out_dir, payload)
    if plots and writer.rows > 1:
        try:
            from .plots import plot_results

            plot_results(out_dir)
        except Exception as exc:  # a plotting failure must not turn a good run into an error
            stream.write(f"warning: plotting failed: {exc}\n")
    if not quiet or status != "ok":
        summary = statistics.as_dict()
        mean_k = "n/a" if summary["mean_K"] is None else f"{summary['mean_K']:.2f}"
        stream.write(
            f"{status}: {statistics.steps}/{scenario.n_steps} steps, mean K {mean_k}, "
            f"capped {summary['capped_steps']}, {time.perf_counter() - started:.1f} s; results in {out_dir}\n"
        )
        if status != "ok":
            stream.write(f"{message}\n")
    stream.flush()
    code = {"ok": EXIT_OK, "interrupted": EXIT_INTERRUPTED}.get(status, EXIT_ERROR)
    return code, assembly is not None and assembly.loads_fmus


def _run_command(args: argparse.Namespace) -> tuple[int, bool]:
    logging.basicConfig(level=args.log_level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    if args.fmu_dir:
        os.environ[FMU_DIR_ENV] = str(Path(args.fmu_dir).resolve())
    try:
        path = Path(args.scenario) if args.scenario else default_scenario_path()
        scenario = _apply_overrides(load_scenario(path), args)
    except ScenarioError as exc:
        sys.stderr.write(f"error: {exc}\n")
        return EXIT_USAGE, False
    return execute(scenario, quiet=args.quiet, plots=not args.no_plots)


def _plot_command(args: argparse.Namespace) -> int:
    from .plots import plot_results

    try:
        written = plot_results(args.results_dir)
    except (FileNotFoundError, ValueError) as exc:
        sys.stderr.write(f"error: {exc}\n")
        return EXIT_USAGE
    for path in written:
        print(path)
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command == "plot":
        return _plot_command(args)
    code, loaded_fmus = _run_command(args)
    if loaded_fmus and argv is None:
        # Files are closed and streams flushed: skip interpreter teardown on purpose.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


if __name__ == "__main__":
    sys.exit(main())
