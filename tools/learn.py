"""``irl learn FILE``: the weights (actor and critic) a recording's transitions teach, the
recorded run's algorithm relearned offline (``irl.services.restore.relearn``)."""

from __future__ import annotations

import json
from pathlib import Path

from irl.services.restore import relearn


def learn(path: str | Path, extra_updates: int = 0) -> dict:
    """``irl learn``: the weights (actor and critic) the recording's transitions teach."""
    algo, cfg, last = relearn(path)
    done = 0
    while done < extra_updates:
        n = algo.update(min(cfg.algorithm.minibatch * 32, extra_updates - done))
        if n == 0:
            break
        done += n
    return {
        "recording": str(path), "run_id": cfg.run_id, "algorithm": algo.name,
        "transitions": algo.n_observed, "db_size": algo.db_size,
        "extra_updates": done, "total_updates": algo.total_updates,
        "equals_last_published": bool(last is not None and done == 0
                                      and last.weights == algo.actor.get_flat().tolist()),
        "actor": algo.actor.get_flat().tolist(), "critic": algo.critic.get_flat().tolist(),
    }


def write_weights(result: dict, out: str | Path) -> Path:
    out = Path(out)
    out.write_text(json.dumps(result))
    return out
