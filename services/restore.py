"""Learning from a recording: the start of a resumed run, and ``irl learn FILE``'s computation.

``relearn`` runs the recorded run's algorithm, built from the recording's config and learner
seed, on the recorded transitions in their recorded order, each with the whole intensity of its
step — the lockstep learner's computation, so for a lockstep recording the actor equals the last
PolicyWeights its learner published, bit for bit. (For a realtime recording it is the learning
the run would have done with unlimited CPU, not what its learner did.) A recording of a resumed
run starts from the recording it resumed (``persist.resume``), recursively.
"""

from __future__ import annotations

from pathlib import Path

from irl.core.algorithms import Algorithm, make_algorithm
from irl.core.config import RunConfig
from irl.core.runner import build_plant
from irl.core.transitions import TransitionBuilder
from irl.messages import PolicyWeights, TransitionMsg
from irl.services.recordings import check_recording, iter_messages


def recording_config(path: str | Path) -> tuple[RunConfig, dict]:
    rec = check_recording(path)
    return RunConfig.model_validate(rec.config), rec.seeds


def recorded(path: str | Path, run_id: str):
    """(transitions deduplicated by step, last PolicyWeights) of the recording, in file order."""
    trs: dict[int, TransitionMsg] = {}
    last: PolicyWeights | None = None
    for suffix, m in iter_messages(Path(path), {"explorer/transition", "learner/weights"}):
        if m.run_id != run_id:
            continue
        if suffix == "explorer/transition":
            trs.setdefault(m.step, m)
        elif last is None or m.version >= last.version:
            last = m
    return list(trs.values()), last


def _learn_all(algo: Algorithm, msgs) -> None:
    build = TransitionBuilder(algo.cfg, algo.plant)
    for m in msgs:
        tr = build.transition(m)
        if tr is not None:
            algo.update(algo.observe(tr))


def relearn(path: str | Path, depth: int = 0) -> tuple[Algorithm, RunConfig, PolicyWeights | None]:
    import torch

    torch.set_num_threads(1)  # the learner's arithmetic
    cfg, seeds = recording_config(path)
    if cfg.persist.resume and depth < 20:
        parent = _resolve(cfg.persist.resume, path)
        algo = resume_algorithm(parent, cfg, depth + 1)
    else:
        algo = make_algorithm(cfg, build_plant(cfg), int(seeds["learner"]))
    msgs, last = recorded(path, cfg.run_id)
    _learn_all(algo, msgs)
    return algo, cfg, last


def _resolve(p: str, beside: str | Path) -> Path:
    q = Path(p)
    return q if q.exists() else Path(beside).parent / q.name


def resume_algorithm(path: str | Path, cfg: RunConfig, depth: int = 0) -> Algorithm:
    """The algorithm at the end of a recording, for a run that continues it: the learner's
    final checkpoint beside the recording when it covers every recorded transition (exact,
    whatever the clock), else ``relearn`` with the actor set to the last published weights."""
    from irl.services.store import load_checkpoint, store_dir_of

    path = Path(path)
    src_cfg, _ = recording_config(path)
    msgs, last = recorded(path, src_cfg.run_id)
    algo = None
    try:
        ck = load_checkpoint(store_dir_of(path))
    except Exception:  # a damaged checkpoint: learn it again instead
        ck = None
    if ck is not None and ck["algo"].n_observed - ck["version_base"] == len(msgs):
        algo = ck["algo"]
    if algo is None:
        algo, _, last = relearn(path, depth)
        if last is not None:
            algo.actor.set_flat(last.weights)
    algo.cfg, algo.a = cfg, cfg.algorithm  # the new run's settings from here on
    return algo
