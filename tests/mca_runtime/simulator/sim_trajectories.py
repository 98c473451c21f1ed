"""Smooth analytic 9-DoF trajectories for the kinematics tests (not a test module)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SmoothTrajectory:
    """Sum of sinusoids per DoF with exact derivatives: pos, vel, acc at any times."""

    amplitude: np.ndarray  # (9, K)
    frequency: np.ndarray  # (9, K) [rad/s]
    phase: np.ndarray  # (9, K)

    def derivative(self, t: np.ndarray, order: int) -> np.ndarray:
        """The ``order``-th time derivative of the DoF positions at times ``t``: (N, 9)."""
        arg = np.asarray(t, float)[:, None, None] * self.frequency + self.phase + order * np.pi / 2
        return np.sum(self.amplitude * self.frequency**order * np.sin(arg), axis=-1)

    def states(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, velocities and accelerations at times ``t``, each (N, 9)."""
        return self.derivative(t, 0), self.derivative(t, 1), self.derivative(t, 2)


def smooth_trajectory(seed: int, scale: np.ndarray, n_terms: int = 3) -> SmoothTrajectory:
    """A random smooth trajectory with |pos_j| <= scale_j and frequencies 0.3-2 Hz."""
    rng = np.random.default_rng(seed)
    weights = rng.dirichlet(np.ones(n_terms), size=9)
    return SmoothTrajectory(
        amplitude=weights * np.asarray(scale, float)[:, None],
        frequency=2 * np.pi * rng.uniform(0.3, 2.0, size=(9, n_terms)),
        phase=rng.uniform(0, 2 * np.pi, size=(9, n_terms)),
    )


def second_derivative(f, t: np.ndarray, h: float) -> np.ndarray:
    """Five-point central second difference of ``f`` (an array function of t) at ``t``."""
    return (-f(t + 2 * h) + 16 * f(t + h) - 30 * f(t) + 16 * f(t - h) - f(t - 2 * h)) / (12 * h * h)


def first_derivative(f, t: np.ndarray, h: float) -> np.ndarray:
    """Five-point central first difference of ``f`` at ``t``."""
    return (-f(t + 2 * h) + 8 * f(t + h) - 8 * f(t - h) + f(t - 2 * h)) / (12 * h)
