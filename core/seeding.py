"""One master seed, independent streams per process (so lockstep runs repeat exactly)."""

from __future__ import annotations

import numpy as np

STREAMS = ("plant", "explorer", "learner")


def derive_seeds(seed: int) -> dict[str, int]:
    children = np.random.SeedSequence(seed).spawn(len(STREAMS))
    return {name: int(c.generate_state(1)[0]) for name, c in zip(STREAMS, children, strict=True)}


def explorer_seed(seed: int, restarts: int = 0) -> np.random.SeedSequence | int:
    """The explorer's random stream: the run's own, or after its ``restarts``-th restart by the
    supervisor a fresh one derived from the run's seed and that count (recorded as the
    ``restart_count`` of its ``launcher/process`` event): a restarted explorer must not repeat
    the exploration noise it already drew, and a replay can still rebuild every stream."""
    base = derive_seeds(seed)["explorer"]
    return base if restarts == 0 else np.random.SeedSequence([base, restarts])
