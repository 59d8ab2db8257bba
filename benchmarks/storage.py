"""Bytes per stored transition in the learner's database (target: at most 64 for cart-pole).

    python -m benchmarks.storage
"""

from __future__ import annotations

import numpy as np

from irl.core.database import TransitionDatabase


def main() -> None:
    db = TransitionDatabase(state_dim=4, action_dim=1)
    rng = np.random.default_rng(0)
    for i in range(100_000):
        db.append(rng.normal(size=4), rng.normal(size=1), 0.5, rng.normal(size=4), -1.6, False, i)
    print(f"{len(db)} transitions: {db.bytes_per_transition} bytes each, "
          f"{db.nbytes_used / 1e6:.1f} MB used, {db.capacity} allocated")


if __name__ == "__main__":
    main()
