"""Results on disk: CSV time history and iteration log (flushed every step), JSON summary.

    time_history.csv   one row per snapshot (row 0 is t0): time, the 12 state components,
                       the 6 official load components, K, trials, final |D r|, load
                       mismatch, capped flag, wall times
    iterations.csv     one row per sub-iteration: step, k, |D r^(k)|, λ^(k)
    summary.json       settings, versions, counts, timings, status ok/interrupted/error
"""
from __future__ import annotations

import csv
import json
import math
import platform
import sys
import time
from importlib import metadata
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from .coupling import StepRecord

TIME_HISTORY = "time_history.csv"
ITERATIONS = "iterations.csv"
SUMMARY = "summary.json"

STATE_COLUMNS = (
    "p_x_m", "p_y_m", "p_z_m",
    "phi_rad", "theta_rad", "psi_rad",
    "v_x_m_s", "v_y_m_s", "v_z_m_s",
    "omega_x_rad_s", "omega_y_rad_s", "omega_z_rad_s",
)
LOAD_COLUMNS = ("F_x_N", "F_y_N", "F_z_N", "M_x_N_m", "M_y_N_m", "M_z_N_m")
STEP_COLUMNS = (
    "K", "trials", "residual_norm", "load_mismatch", "capped",
    "time_aero_s", "time_structure_s", "time_fmi_s", "time_master_s", "time_step_s",
)
HEADER = ("step", "t_s", *STATE_COLUMNS, *LOAD_COLUMNS, *STEP_COLUMNS)
ITERATION_HEADER = ("step", "k", "residual_norm", "lambda")

PACKAGES = ("flapcosim", "numpy", "numba", "mujoco", "fmpy", "pythonfmu", "matplotlib")


def package_versions() -> dict[str, str]:
    versions = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def _number(value: float) -> str:
    return repr(float(value))  # repr round-trips a double exactly


class ResultsWriter:
    """An observer of the run loop that writes each step as it arrives."""

    def __init__(self, out_dir: str | Path) -> None:
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self._history: TextIO = (self.out_dir / TIME_HISTORY).open("w", newline="")
        self._iterations: TextIO = (self.out_dir / ITERATIONS).open("w", newline="")
        self._history_csv = csv.writer(self._history)
        self._iterations_csv = csv.writer(self._iterations)
        self._history_csv.writerow(HEADER)
        self._iterations_csv.writerow(ITERATION_HEADER)
        self._flush()
        self.rows = 0

    def _flush(self) -> None:
        self._history.flush()
        self._iterations.flush()

    def on_start(self, t0: float, state: np.ndarray, load: np.ndarray) -> None:
        nan = "nan"
        self._history_csv.writerow(
            [0, _number(t0), *map(_number, state), *map(_number, load), 0, 0, nan, nan, 0, 0.0, 0.0, 0.0, 0.0, 0.0]
        )
        self.rows += 1
        self._flush()

    def on_step(self, record: StepRecord) -> None:
        self._history_csv.writerow(
            [
                record.n, _number(record.t), *map(_number, record.state), *map(_number, record.load),
                record.iterations, record.trials, _number(record.residual_norm), _number(record.load_mismatch),
                int(record.capped), _number(record.time_aero_s), _number(record.time_structure_s),
                _number(record.time_fmi_s), _number(record.time_master_s), _number(record.time_total_s),
            ]
        )
        for k, residual in enumerate(record.residual_history):
            factor = record.factor_history[k] if k < len(record.factor_history) else math.nan
            self._iterations_csv.writerow([record.n, k, _number(residual), _number(factor)])
        self.rows += 1
        self._flush()

    def close(self) -> None:
        for handle in (self._history, self._iterations):
            if not handle.closed:
                handle.flush()
                handle.close()


class StepStatistics:
    """Running per-step figures for the summary (kept even when records are not)."""

    def __init__(self) -> None:
        self.steps = 0
        self.capped_steps: list[int] = []
        self.iterations: list[int] = []
        self.residuals: list[float] = []
        self.mismatch: list[float] = []
        self.times = {"aero": 0.0, "structure": 0.0, "fmi": 0.0, "master": 0.0, "step": 0.0}

    def on_start(self, t0: float, state: np.ndarray, load: np.ndarray) -> None:
        pass

    def on_step(self, record: StepRecord) -> None:
        self.steps += 1
        if record.capped:
            self.capped_steps.append(record.n)
        self.iterations.append(record.iterations)
        self.residuals.append(record.residual_norm)
        self.mismatch.append(record.load_mismatch)
        self.times["aero"] += record.time_aero_s
        self.times["structure"] += record.time_structure_s
        self.times["fmi"] += record.time_fmi_s
        self.times["master"] += record.time_master_s
        self.times["step"] += record.time_total_s

    def as_dict(self) -> dict[str, Any]:
        def finite_max(values: list[float]) -> float | None:
            finite = [v for v in values if math.isfinite(v)]
            return max(finite) if finite else None

        n = max(self.steps, 1)
        return {
            "steps": self.steps,
            "capped_steps": len(self.capped_steps),
            "capped_step_indices": self.capped_steps[:100],
            "mean_K": float(np.mean(self.iterations)) if self.iterations else None,
            "max_K": max(self.iterations) if self.iterations else None,
            "mean_trials": float(np.mean(self.iterations)) + 1.0 if self.iterations else None,
            "max_final_residual": finite_max(self.residuals),
            "max_load_mismatch": finite_max(self.mismatch),
            "wall_time_per_step_s": {k: v / n for k, v in self.times.items()},
            "wall_time_total_s": dict(self.times),
        }


def write_summary(out_dir: str | Path, payload: dict[str, Any]) -> Path:
    """Write summary.json atomically (a half-written summary is worse than none)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / SUMMARY
    temporary = out_dir / (SUMMARY + ".tmp")
    full = {
        "written_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "versions": package_versions(),
        "command": sys.argv,
        **payload,
    }
    temporary.write_text(json.dumps(full, indent=2, default=_json_default) + "\n")
    temporary.replace(target)
    return target


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return repr(value)


def read_time_history(out_dir: str | Path) -> dict[str, np.ndarray]:
    """Columns of time_history.csv by name (NaN for 'nan' cells)."""
    path = Path(out_dir) / TIME_HISTORY
    if not path.is_file():
        raise FileNotFoundError(f"no {TIME_HISTORY} in {out_dir}")
    with path.open(newline="") as handle:
        reader = csv.reader(handle)
        header = next(reader, None)
        if header is None:
            raise ValueError(f"{path} is empty")
        rows = [row for row in reader if len(row) == len(header)]
    data = np.array(rows, dtype=float).reshape(len(rows), len(header))
    return {name: data[:, i] for i, name in enumerate(header)}
