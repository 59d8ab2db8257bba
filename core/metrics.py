"""Learning-curve figures of chapter 7, step-weighted as spec-deviations 14 defines them."""

from __future__ import annotations

import numpy as np


def step_weighted_curve(rewards, steps, window: int = 10) -> np.ndarray:
    """Point k: total reward of trials k-window+1..k over their total steps (k >= window-1)."""
    R = np.cumsum(np.asarray(rewards, dtype=float))
    S = np.cumsum(np.asarray(steps, dtype=float))
    if len(R) < window:
        return np.empty(0)
    R = np.concatenate([[0.0], R])
    S = np.concatenate([[0.0], S])
    return (R[window:] - R[:-window]) / (S[window:] - S[:-window])


def trials_to_threshold(rewards, steps, threshold: float, window: int = 10) -> int | None:
    """Number of trials after which the window's step-weighted average first reaches threshold."""
    curve = step_weighted_curve(rewards, steps, window)
    hits = np.nonzero(curve >= threshold)[0]
    return int(hits[0]) + window if len(hits) else None


def step_weighted_average(rewards, steps) -> float:
    return float(np.sum(rewards) / np.sum(steps))
