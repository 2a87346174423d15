"""`flapcosim resume DIR`: continue a killed or interrupted run from its last checkpoint.

A checkpoint holds the run's recipe (the scenario file and the command-line overrides,
paths made absolute) and the SHA-256 of the scenario and vehicle files. Resuming
rebuilds the scenario from the recipe, refuses if either file changed, builds and
initializes the components as a fresh run would, puts them back at the checkpoint's
step, cuts the results files back to what they held then, and carries on: the
results equal an uninterrupted run's (wall-time columns aside).
"""
from __future__ import annotations

import argparse
import fcntl
import json
import os
import sys
from pathlib import Path
from typing import Any

from .assembly import FMU_DIR_ENV
from .checkpoint import (
    CHECKPOINT_FILE,
    Checkpoint,
    CheckpointError,
    Checkpointer,
    check_checkpointable,
    checkpoint_path,
    file_sha256,
    read_checkpoint,
    restore_statistics,
)
from .components import Component
from .results import SUMMARY, ResultsWriter, StepStatistics
from .scenario import Scenario, ScenarioError, load_scenario

OVERRIDE_KEYS = ("mode", "accelerator", "structure", "aero", "aero_fmu", "duration")


def _absolute_if_path(value: str | None) -> str | None:
    if value is None or not value.endswith(".fmu"):
        return value
    return str(Path(value).resolve())


def run_recipe(scenario_path: str | Path, args: argparse.Namespace) -> dict[str, Any]:
    """What `flapcosim run` was asked, as plain data a later resume can replay."""
    overrides = {key: getattr(args, key, None) for key in OVERRIDE_KEYS}
    overrides["structure"] = _absolute_if_path(overrides["structure"])
    overrides["aero_fmu"] = None if overrides["aero_fmu"] is None else str(Path(overrides["aero_fmu"]).resolve())
    return {"scenario_file": str(Path(scenario_path).resolve()), "overrides": overrides,
            "fmu_dir": os.environ.get(FMU_DIR_ENV)}


def scenario_from_recipe(recipe: dict[str, Any], out_dir: str | Path) -> Scenario:
    from .cli import _apply_overrides

    if recipe.get("fmu_dir") and not os.environ.get(FMU_DIR_ENV):
        os.environ[FMU_DIR_ENV] = recipe["fmu_dir"]
    namespace = argparse.Namespace(**{key: recipe["overrides"].get(key) for key in OVERRIDE_KEYS}, out=str(out_dir))
    return _apply_overrides(load_scenario(recipe["scenario_file"]), namespace)


def _input_hashes(scenario: Scenario) -> dict[str, str]:
    files = {"vehicle": scenario.vehicle}
    if scenario.source is not None:
        files["scenario"] = scenario.source
    return {role: file_sha256(path) for role, path in files.items()}


LOCK_FILE = ".flapcosim.lock"


def _lock_folder(out_dir: Path) -> int:
    """An exclusive lock on the results folder: two processes must never write one run."""
    out_dir.mkdir(parents=True, exist_ok=True)
    descriptor = os.open(out_dir / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(descriptor)
        raise CheckpointError(f"another flapcosim process is writing {out_dir}; wait for it or stop it first") from None
    return descriptor


class RunContinuity:
    """What `execute` needs for checkpoints: fresh-run clean-up, resume offsets, the Checkpointer."""

    def __init__(self, scenario: Scenario, out_dir: Path, every: int | None, recipe: dict[str, Any] | None,
                 resume_from: Checkpoint | None) -> None:
        self.scenario = scenario
        self.out_dir = Path(out_dir)
        self.every = every
        self.recipe = recipe
        self.resume_from = resume_from
        self._checkpointer: Checkpointer | None = None
        self._lock: int | None = None
        if every is not None or resume_from is not None:
            self._lock = _lock_folder(self.out_dir)
        if resume_from is None:
            # A fresh run replaces the results: an older checkpoint or summary no longer fits them.
            for stale in (checkpoint_path(self.out_dir), self.out_dir / SUMMARY):
                stale.unlink(missing_ok=True)

    @property
    def results_offsets(self) -> dict[str, int] | None:
        return None if self.resume_from is None else self.resume_from.meta["results_offsets"]

    @property
    def resumed_from_steps(self) -> list[int]:
        if self.resume_from is None:
            return []
        return [*self.resume_from.meta.get("resumed_from_steps", []), self.resume_from.step]

    @property
    def wall_time_before_s(self) -> float:
        return 0.0 if self.resume_from is None else float(self.resume_from.meta["wall_time_s"])

    def restore_progress(self, statistics: StepStatistics, progress: Any) -> None:
        if self.resume_from is not None:
            restore_statistics(statistics, self.resume_from.section("statistics"))
            progress.done = self.resume_from.step
            progress.iterations = sum(statistics.iterations)
            progress.capped = len(statistics.capped_steps)

    def checkpointer(self, aero: Component, structure: Component, writer: ResultsWriter,
                     statistics: StepStatistics) -> Checkpointer | None:
        if self.every is None:
            return None
        check_checkpointable(aero, structure)
        if self.recipe is None:
            raise CheckpointError("checkpoints need the run's recipe (scenario file and overrides) to resume from")
        meta = {
            "recipe": self.recipe,
            "checkpoint_every": self.every,
            "n_steps": self.scenario.n_steps,
            "dt": self.scenario.dt,
            "input_sha256": _input_hashes(self.scenario),
            "resumed_from_steps": self.resumed_from_steps,
        }
        self._checkpointer = Checkpointer(self.out_dir, self.every, meta, writer, statistics, self.wall_time_before_s)
        return self._checkpointer

    def close(self) -> None:
        """Release the results folder (the lock also goes when the process dies)."""
        if self._lock is not None:
            os.close(self._lock)
            self._lock = None

    def summary_fields(self, wall_time_s: float) -> dict[str, Any]:
        fields: dict[str, Any] = {"wall_time_all_sessions_s": self.wall_time_before_s + wall_time_s}
        if self.resume_from is not None:
            fields["resumed_from_steps"] = self.resumed_from_steps
        if self._checkpointer is not None:
            c = self._checkpointer
            fields["checkpoint"] = {
                "every": c.every, "writes": c.writes, "write_time_s": c.write_time_s,
                "bytes": c.bytes_written, "file": str(c.path),
            }
        return fields


def run_is_complete(out_dir: str | Path) -> bool:
    """summary.json says the run finished every step it was asked for."""
    path = Path(out_dir) / SUMMARY
    try:
        summary = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return False
    return summary.get("status") == "ok" and summary.get("steps_done") == summary.get("steps_requested")


def resume(out_dir: str | Path, quiet: bool = False, plots: bool = True, checkpoint_every: int | None = None,
           stream=None) -> tuple[int, bool]:
    """Continue the run in out_dir; returns (exit status, whether FMUs were loaded)."""
    from .cli import EXIT_OK, EXIT_USAGE, execute

    stream = stream if stream is not None else sys.stderr
    out_dir = Path(out_dir).resolve()
    if run_is_complete(out_dir):
        stream.write(f"nothing to resume: the run in {out_dir} finished all its steps\n")
        return EXIT_OK, False
    try:
        checkpoint = read_checkpoint(out_dir / CHECKPOINT_FILE)
        scenario = scenario_from_recipe(checkpoint.meta["recipe"], out_dir)
        for role, digest in checkpoint.meta["input_sha256"].items():
            path = scenario.vehicle if role == "vehicle" else scenario.source
            if file_sha256(path) != digest:
                raise CheckpointError(f"the {role} file {path} changed since the checkpoint was written; "
                                      "a resumed run would not continue the same run")
        if scenario.n_steps != checkpoint.meta["n_steps"]:
            raise CheckpointError(f"the recipe now gives {scenario.n_steps} steps, the checkpoint's run had {checkpoint.meta['n_steps']}")
    except (CheckpointError, ScenarioError) as exc:
        stream.write(f"error: {exc}\n")
        return EXIT_USAGE, False
    every = checkpoint_every or int(checkpoint.meta["checkpoint_every"])
    if not quiet:
        stream.write(f"resuming {out_dir} at step {checkpoint.step}/{scenario.n_steps}\n")
    return execute(scenario, quiet=quiet, plots=plots, stream=stream, checkpoint_every=every,
                   recipe=checkpoint.meta["recipe"], resume_from=checkpoint)


def add_resume_parser(commands: Any) -> None:
    parser = commands.add_parser("resume", help="continue a killed or interrupted run from its last checkpoint")
    parser.add_argument("results_dir", help="the results folder of a run started with --checkpoint-every")
    parser.add_argument("--quiet", action="store_true", help="no progress bar, no final report")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    parser.add_argument("--checkpoint-every", type=int, metavar="N", help="checkpoint interval from now on (default: the run's)")
    parser.add_argument("--fmu-dir", help=f"folder to look for FMUs in first (also ${FMU_DIR_ENV})")
    parser.add_argument("--log-level", default="WARNING", type=str.upper, choices=("DEBUG", "INFO", "WARNING", "ERROR"))


def resume_command(args: argparse.Namespace) -> tuple[int, bool]:
    import logging

    from .cli import EXIT_USAGE

    logging.basicConfig(level=args.log_level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    if args.fmu_dir:
        os.environ[FMU_DIR_ENV] = str(Path(args.fmu_dir).resolve())
    if args.checkpoint_every is not None and args.checkpoint_every < 1:
        sys.stderr.write(f"error: command line: --checkpoint-every = {args.checkpoint_every!r} must be >= 1\n")
        return EXIT_USAGE, False
    return resume(args.results_dir, quiet=args.quiet, plots=not args.no_plots, checkpoint_every=args.checkpoint_every)
