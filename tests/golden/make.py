"""Golden hashes of the lockstep behaviour: for every profile in deploy/profiles/, seed 1, the
first 500 transitions of the in-process lockstep run and the actor's and critic's weights after
them, each as a SHA-256 of their float64 bytes.

Written once before the restructuring of issue 10 (``python -m tests.golden.make``) and
checked by tests/test_golden.py: a change that alters arithmetic on purpose must say so by
writing the file again in its own commit.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np

STEPS = 500
HERE = Path(__file__).resolve().parent
GOLDEN = HERE / "lockstep-seed1.json"
PROFILES = HERE.parent.parent / "deploy" / "profiles"


def _digest(arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(np.asarray(a, dtype=np.float64)).tobytes())
    return h.hexdigest()


def hashes(profile: str) -> dict[str, str]:
    """The transitions' and the weights' hashes of ``profile`` at seed 1 after STEPS steps."""
    from irl.core.runner import run_lockstep
    from irl.tools.profiles import build_config

    # The reference path: compiled backends are tested against it (tests/test_kernels*.py).
    cfg = build_config(profile, {"seed": 1, "algorithm.backend": "torch"})
    res = run_lockstep(cfg, keep_transitions=True, max_steps=STEPS)
    fields = []
    for tr in res.transitions:
        fields += [tr.x, tr.u, [tr.r], tr.x_next, [tr.logphi], [tr.terminal], [tr.trial]]
    algo = res.algorithm
    return {"transitions": _digest(fields),
            "weights": _digest([algo.actor.get_flat(), algo.critic.get_flat()]),
            "n": len(res.transitions)}


def main() -> None:
    names = sorted(p.stem for p in PROFILES.glob("*.toml"))
    out = {}
    for name in names:
        out[name] = hashes(name)
        print(name, out[name]["transitions"][:12], out[name]["weights"][:12], file=sys.stderr)
    GOLDEN.write_text(json.dumps(out, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    main()
