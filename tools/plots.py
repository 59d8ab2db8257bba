"""Learning-curve figures: a recording's or a run's curve, and the common finish of every
figure (grid, legend, layout, file)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from irl.core.metrics import step_weighted_curve
from irl.services.recordings import Recording
from irl.tools.thesis import threshold, ylim


def plot_recording(rec: Recording, out: str | Path | None = None, window: int = 10) -> Path:
    """The recording's learning curve (PNG beside it unless ``out`` is given)."""
    out = Path(out) if out else rec.path.with_suffix(".png")
    return plot_curve(rec.rewards, rec.steps, rec.config, out, window)


def plot_curve(rewards, steps, config: dict, out: Path, window: int = 10) -> Path:
    """Step-weighted average reinforcement over `window` trials vs trial, per-trial means."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=110)
    r, s = np.asarray(rewards), np.asarray(steps)
    if len(r):
        trial = np.arange(1, len(r) + 1)
        ax.plot(trial, r / np.maximum(s, 1), ".", ms=3, alpha=0.35, color="grey",
                label="per-trial mean reward")
        curve = step_weighted_curve(r, s, window)
        if len(curve):
            ax.plot(trial[window - 1:], curve, lw=2, label=f"step-weighted, {window} trials")
    plant = config.get("plant", {}).get("name", "")
    if (thr := threshold(plant)) is not None:
        ax.axhline(thr, ls="--", color="k", lw=1, label=f"threshold {thr}")
    a = config.get("algorithm", {}).get("name", "?")
    ax.set(xlabel="trial", ylabel="average reinforcement",
           title=f"{plant} / {a} / seed {config.get('seed')} ({config.get('clock')})",
           ylim=ylim(plant))
    return save_figure(fig, ax, out)


def save_figure(fig, ax, out: Path) -> Path:
    """The common finish of every learning-curve figure."""
    import matplotlib.pyplot as plt

    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out
