"""``irl learn FILE``: the weights (actor and critic) a recording's transitions teach, the
recorded run's algorithm relearned offline (``irl.services.restore.relearn``).

A progress bar over the transitions replayed (and the extra updates) goes to stderr, as
``irl.tools.train.progress_bar`` says: the result and what is printed are the same without it."""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from pathlib import Path

from irl.messages import TransitionMsg
from irl.services.restore import relearn
from irl.tools.train import progress_bar


def learn(path: str | Path, extra_updates: int = 0, progress: bool | None = None) -> dict:
    """``irl learn``: the weights (actor and critic) the recording's transitions teach.
    ``progress``: bars over the replay and the extra updates (``progress_enabled``)."""

    def replay_bar(msgs: Sequence[TransitionMsg]) -> Iterable[TransitionMsg]:
        # Known only once the recording is read: the number of transitions, the bar's total.
        return progress_bar(progress, iterable=msgs, total=len(msgs), desc="replay",
                            unit="transition")

    algo, cfg, last = relearn(path, progress=replay_bar)
    done = 0
    with progress_bar(progress if extra_updates else False, total=extra_updates,
                      desc="extra updates", unit="update") as bar:
        while done < extra_updates:
            n = algo.update(min(cfg.algorithm.minibatch * 32, extra_updates - done))
            if n == 0:
                break
            done += n
            bar.update(n)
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
