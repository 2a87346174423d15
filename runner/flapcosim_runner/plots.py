"""PNG plots of a results folder: trajectory, attitude, loads, iterations per step."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .results import read_time_history


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # files only: no display needed, no GUI backend dragged in
    import matplotlib.pyplot as plt

    return plt


def plot_results(out_dir: str | Path) -> list[Path]:
    """Write trajectory.png, attitude.png, loads.png, iterations.png into out_dir; return their paths."""
    out_dir = Path(out_dir)
    data = read_time_history(out_dir)
    if data["t_s"].size == 0:
        raise ValueError(f"{out_dir}: the time history holds no rows to plot")
    plt = _pyplot()
    t = data["t_s"]
    written: list[Path] = []

    def save(fig, name: str) -> None:
        fig.tight_layout()
        path = out_dir / name
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    # Earth z is down: plot altitude (-z) against the distance flown.
    axes[0].plot(data["p_x_m"], -data["p_z_m"])
    axes[0].set_xlabel("x (north) [m]")
    axes[0].set_ylabel("altitude -z [m]")
    axes[0].set_title("trajectory (side view)")
    axes[0].axis("equal")
    for key, label in (("p_x_m", "x"), ("p_y_m", "y"), ("p_z_m", "z")):
        axes[1].plot(t, data[key], label=label)
    axes[1].set_xlabel("t [s]")
    axes[1].set_ylabel("CG position, Earth axes [m]")
    axes[1].legend()
    save(fig, "trajectory.png")

    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for key, label in (("phi_rad", "roll"), ("theta_rad", "pitch"), ("psi_rad", "yaw")):
        axes[0].plot(t, np.degrees(data[key]), label=label)
    axes[0].set_ylabel("Euler angles [deg]")
    axes[0].legend()
    for key, label in (("omega_x_rad_s", "x"), ("omega_y_rad_s", "y"), ("omega_z_rad_s", "z")):
        axes[1].plot(t, np.degrees(data[key]), label=label)
    axes[1].set_ylabel("angular velocity, Earth axes [deg/s]")
    axes[1].set_xlabel("t [s]")
    axes[1].legend()
    save(fig, "attitude.png")

    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for key in ("F_x_N", "F_y_N", "F_z_N"):
        axes[0].plot(t, data[key], label=key.split("_")[1])
    axes[0].set_ylabel("aero force, Earth axes [N]")
    axes[0].legend()
    for key in ("M_x_N_m", "M_y_N_m", "M_z_N_m"):
        axes[1].plot(t, data[key], label=key.split("_")[1])
    axes[1].set_ylabel("aero moment about CG [N m]")
    axes[1].set_xlabel("t [s]")
    axes[1].legend()
    save(fig, "loads.png")

    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    steps = data["step"][1:]
    axes[0].step(steps, data["K"][1:], where="mid")
    capped = data["capped"][1:] > 0
    if np.any(capped):
        axes[0].plot(steps[capped], data["K"][1:][capped], "rx", label="capped at k_max")
        axes[0].legend()
    axes[0].set_ylabel("sub-iterations K")
    residual = data["residual_norm"][1:]
    finite = np.isfinite(residual) & (residual > 0)
    if np.any(finite):
        axes[1].semilogy(steps[finite], residual[finite], label="final |D r|")
    mismatch = data["load_mismatch"][1:]
    finite_m = np.isfinite(mismatch) & (mismatch > 0)
    if np.any(finite_m):
        axes[1].semilogy(steps[finite_m], mismatch[finite_m], label="|l_hat - l| [N, N m]")
    if np.any(finite) or np.any(finite_m):
        axes[1].legend()
    axes[1].set_xlabel("step")
    save(fig, "iterations.png")
    return written
