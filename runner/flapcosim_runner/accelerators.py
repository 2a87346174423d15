"""Interface-iteration accelerators: one object, one method, `next_iterate(x, x_tilde)`.

The coupling step calls `start_step()` before the first update of each snapshot and
`next_iterate(x^(k), x̃^(k))` for every update; the accelerator returns x^(k+1) and
keeps `last_factor` (the λ^(k) it used) for the logs. New schemes (quasi-Newton, ...)
implement the same three members and swap in without touching the step.
"""
from __future__ import annotations

from typing import Protocol

import numpy as np


class Accelerator(Protocol):
    last_factor: float
    last_guarded: bool

    def start_step(self) -> None: ...

    def next_iterate(self, x: np.ndarray, x_tilde: np.ndarray) -> np.ndarray: ...


class ConstantRelaxation:
    """x^(k+1) = x^(k) + λ r^(k) with a fixed λ (λ = 1 is plain fixed-point iteration)."""

    def __init__(self, factor: float) -> None:
        if not (np.isfinite(factor) and factor > 0.0):
            raise ValueError(f"constant relaxation factor must be a positive finite number, got {factor!r}")
        self.factor = float(factor)
        self.last_factor = float("nan")
        self.last_guarded = False

    def start_step(self) -> None:
        self.last_factor = float("nan")

    def next_iterate(self, x: np.ndarray, x_tilde: np.ndarray) -> np.ndarray:
        self.last_factor = self.factor
        return x + self.factor * (x_tilde - x)


class AitkenRelaxation:
    """Aitken Δ² dynamic relaxation in the D-weighted inner product (spec §5, §8).

        λ^(0) = λ_init
        λ^(k) = −λ^(k−1) ⟨D r^(k−1), D(r^(k) − r^(k−1))⟩ / ‖D(r^(k) − r^(k−1))‖²
        guard: ‖D(r^(k) − r^(k−1))‖² ≤ ε_div ‖D r^(k−1)‖²  ⇒  λ^(k) = λ_init
    """

    def __init__(self, weights: np.ndarray, lambda_init: float = 0.5, eps_div: float = 1e-20) -> None:
        self.weights = np.asarray(weights, dtype=float).copy()
        self.lambda_init = float(lambda_init)
        self.eps_div = float(eps_div)
        self.start_step()

    def start_step(self) -> None:
        self._previous_weighted_residual: np.ndarray | None = None
        self._previous_factor = self.lambda_init
        self.last_factor = float("nan")
        self.last_guarded = False

    def factor(self, weighted_residual: np.ndarray) -> float:
        """λ^(k) from D r^(k) and the previous iteration's D r^(k−1) and λ^(k−1)."""
        previous = self._previous_weighted_residual
        guarded = False
        if previous is None:
            factor = self.lambda_init
        else:
            change = weighted_residual - previous
            denominator = float(change @ change)
            if denominator <= self.eps_div * float(previous @ previous):
                # Consecutive residuals agree to ~sqrt(eps_div): the secant is noise.
                factor = self.lambda_init
                guarded = True
            else:
                factor = -self._previous_factor * float(previous @ change) / denominator
        self._previous_weighted_residual = weighted_residual.copy()
        self._previous_factor = factor
        self.last_factor = factor
        self.last_guarded = guarded
        return factor

    def next_iterate(self, x: np.ndarray, x_tilde: np.ndarray) -> np.ndarray:
        residual = x_tilde - x
        return x + self.factor(self.weights * residual) * residual


def make_accelerator(kind: str, weights: np.ndarray, lambda_init: float, eps_div: float) -> Accelerator:
    """'aitken' (the spec's) or 'constant' (λ_init for every update)."""
    if kind == "aitken":
        return AitkenRelaxation(weights, lambda_init=lambda_init, eps_div=eps_div)
    if kind == "constant":
        return ConstantRelaxation(lambda_init)
    raise ValueError(f"unknown accelerator {kind!r}; expected 'aitken' or 'constant'")
