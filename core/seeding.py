"""One master seed, independent streams per process (so lockstep runs repeat exactly)."""

from __future__ import annotations

import numpy as np

STREAMS = ("plant", "explorer", "learner")


def derive_seeds(seed: int) -> dict[str, int]:
    children = np.random.SeedSequence(seed).spawn(len(STREAMS))
    return {name: int(c.generate_state(1)[0]) for name, c in zip(STREAMS, children, strict=True)}
