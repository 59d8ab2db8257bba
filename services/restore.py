"""Learning from a recording: the start of a resumed run, and ``irl learn FILE``'s computation.

``relearn`` runs the recorded run's algorithm, built from the recording's config and learner
seed, on the recorded transitions in their recorded order, each with the whole intensity of its
step — the lockstep learner's computation, so for a lockstep recording the actor equals the last
PolicyWeights its learner published, bit for bit. (For a realtime recording it is the learning
the run would have done with unlimited CPU, not what its learner did.) A recording of a resumed
run starts from the recording it resumed (``persist.resume``), recursively.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

from irl.core.algorithms import Algorithm, make_algorithm
from irl.core.config import RunConfig
from irl.core.plants import build_plant
from irl.core.transitions import TransitionBuilder
from irl.messages import PolicyWeights, TransitionMsg
from irl.services.recordings import check_recording, iter_messages
from irl.services.store import (
    CHECKPOINT,
    CheckpointError,
    read_checkpoint,
    restore_checkpoint,
    store_dir_of,
)

log = logging.getLogger(__name__)


def recording_config(path: str | Path) -> tuple[RunConfig, dict]:
    rec = check_recording(path)
    return RunConfig.from_recorded(rec.config), rec.seeds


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


# Wraps the transitions about to be replayed, e.g. ``tqdm`` for ``irl learn``'s progress bar.
Progress = Callable[[Sequence[TransitionMsg]], Iterable[TransitionMsg]]


def _learn_all(algo: Algorithm, msgs, progress: Progress | None = None) -> None:
    build = TransitionBuilder(algo.cfg, algo.plant)
    for m in progress(msgs) if progress is not None else msgs:
        tr = build.transition(m)
        if tr is not None:
            algo.update(algo.observe(tr))


def relearn(path: str | Path, depth: int = 0, progress: Progress | None = None,
            ) -> tuple[Algorithm, RunConfig, PolicyWeights | None]:
    """``progress``, if given, wraps this recording's transitions as they are replayed (not a
    resumed run's parent's, learned first)."""
    import torch

    torch.set_num_threads(1)  # the learner's arithmetic
    cfg, seeds = recording_config(path)
    if cfg.persist.resume and depth < 20:
        parent = _resolve(cfg.persist.resume, path)
        algo = resume_algorithm(parent, cfg, depth + 1)
    else:
        algo = make_algorithm(cfg, build_plant(cfg), int(seeds["learner"]))
    msgs, last = recorded(path, cfg.run_id)
    _learn_all(algo, msgs, progress)
    return algo, cfg, last


def _resolve(p: str, beside: str | Path) -> Path:
    q = Path(p)
    return q if q.exists() else Path(beside).parent / q.name


def resume_algorithm(path: str | Path, cfg: RunConfig, depth: int = 0) -> Algorithm:
    """The algorithm at the end of a recording, built for ``cfg`` (the run that continues it,
    whose settings apply from here on) with the recording's state: the learner's final
    checkpoint beside the recording when it covers every recorded transition (exact, whatever
    the clock), else ``relearn`` with the actor set to the last published weights.

    A damaged checkpoint (not an npz, cut short, failing its hash, another format version) is
    logged and the recording learned again; a state cfg cannot take (another algorithm, networks
    of other sizes) is a CheckpointError."""
    path = Path(path)
    src_cfg, _ = recording_config(path)
    msgs, last = recorded(path, src_cfg.run_id)
    ck_path, intact = _intact_checkpoint(path)
    if intact is not None:
        ck = restore_checkpoint(ck_path, *intact, cfg)
        if ck.algo.n_observed - ck.version_base == len(msgs):
            return ck.algo
    algo, _, last = relearn(path, depth)
    if last is not None and last.version == len(msgs):  # the last version's (lockstep: the
        algo.actor.set_flat(last.weights)  # relearned actor already; realtime: what acted)
    return continued(algo, cfg, path)


def continued(algo: Algorithm, cfg: RunConfig, source: str | Path) -> Algorithm:
    """A fresh algorithm for ``cfg`` holding ``algo``'s state; CheckpointError (one line naming
    ``source``) if cfg's algorithm is another or its networks have other sizes."""
    if algo.name != cfg.algorithm.name:
        raise CheckpointError(f"{source}: learned by {algo.name}, not by this run's algorithm "
                              f"{cfg.algorithm.name}")
    new = make_algorithm(cfg, build_plant(cfg), 0)  # the seed is irrelevant: state overwritten
    try:
        new.load_state_dict(algo.state_dict())
    except (ValueError, TypeError) as e:
        raise CheckpointError(f"{source}: its learner's state does not fit this run's config: "
                              f"{' '.join(str(e).split())}") from None
    return new


def check_resumable(path: str | Path, cfg: RunConfig) -> None:
    """Raise CheckpointError now, before any process starts, if a run of ``cfg`` cannot continue
    the recording: another algorithm, networks of other sizes, or an intact checkpoint beside it
    that cfg cannot take (a damaged one would be learned again)."""
    src_cfg, _ = recording_config(path)
    ck_path, intact = _intact_checkpoint(path, quiet=True)
    if intact is not None:
        restore_checkpoint(ck_path, *intact, cfg)
    else:
        continued(make_algorithm(src_cfg, build_plant(src_cfg), 0), cfg, path)


def _intact_checkpoint(recording: Path, quiet: bool = False):
    """The learner checkpoint beside a recording: its path, and its header and arrays if it is
    there and intact (a damaged one is logged unless ``quiet``)."""
    ck_path = store_dir_of(recording) / CHECKPOINT
    if not ck_path.exists():
        return ck_path, None
    try:
        return ck_path, read_checkpoint(ck_path)
    except CheckpointError as e:
        if not quiet:
            log.warning("%s: learning %s again instead", e, Path(recording).name)
        return ck_path, None
