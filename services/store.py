"""The learner's append-only store: what it needs to rebuild its database after a crash.

Layout, ``<recordings_dir>/<run_id>.learner/``:

* ``transitions.bin`` — every TransitionMsg the learner took into its database, in the order
  learned, appended and flushed *before* the transition is learned: a binary log of checksummed
  records, every float64 bit for bit, about 64 B a cart-pole transition
  (``services/transition_log.py``). A record cut by a crash is detected and dropped (the
  transition is in the run's MCAP). A store of an older irl, ``transitions.jsonl`` (one JSON
  line per transition), is read and rewritten in the binary form.
* ``checkpoint.npz`` — the algorithm's state as data (``Algorithm.state_dict``, core/state.py:
  every network's flat weights, the database and its ring, the random generator's state, the
  reshuffler's permutation and position, the intensity carry, traces, counters): its arrays as
  ``.npy`` members, and a JSON header (member ``__header__``, a string) with the format version,
  the algorithm's name, the run's full config, the numpy/torch/irl versions, the store lines the
  checkpoint covers, the version base of a resumed run, the learner's publisher sequence
  numbers, the state's JSON values and a SHA-256 of all of it (services/archive.py). Written
  to a temporary file and renamed, so it is always whole.

Loading (``load_checkpoint``) builds a fresh algorithm from the run's config and pours the state
into it. Nothing is unpickled (``allow_pickle=False``; a record type in the state comes from a
fixed list): a file that is not such an archive, is cut short, fails its hash (damaged, or
altered without recomputing it: the hash is a check, not a signature), has another format
version, is another algorithm's or does not fit the config (a network of another size) raises
``CheckpointError``, one line naming the file. A ``checkpoint.pt`` of an older irl (a pickle) is
never read: the store's transitions are learned again instead.

The store's existence is what tells a (re)started learner that it is a restart: the launcher
removes it (``reset``) when it starts a fresh run.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import ValidationError

from irl.core.config import RunConfig
from irl.messages import TransitionMsg
from irl.services.archive import ArchiveError, read_archive, write_archive
from irl.services.transition_log import TransitionLog, read_log, write_log

if TYPE_CHECKING:
    from irl.core.algorithms import Algorithm


class CheckpointError(ValueError):
    """A checkpoint that cannot be restored (damaged, tampered, another algorithm's): one line."""


TRANSITIONS = "transitions.bin"
LEGACY_TRANSITIONS = "transitions.jsonl"  # irl before the binary log
CHECKPOINT = "checkpoint.npz"
FORMAT, FORMAT_VERSION = "irl-checkpoint", 1


@dataclass
class Checkpoint:
    """A loaded checkpoint: the algorithm (built for the loading run's config) and where the
    learner was."""

    algo: Algorithm
    version_base: int  # transitions of the resumed recording (0 for a fresh run)
    lines: int  # store lines the checkpoint covers
    seqs: dict[str, int]  # the learner's publisher sequence numbers


def store_dir(cfg: RunConfig) -> Path:
    return Path(cfg.recordings_dir) / f"{cfg.run_id}.learner"


def store_dir_of(recording: str | Path) -> Path:
    """The learner store beside a recording ``<run>.mcap``."""
    p = Path(recording)
    return p.with_name(p.name.removesuffix(".mcap") + ".learner")


def run_files(cfg: RunConfig) -> list[Path]:
    """The run's MCAP files in order: ``<run>.mcap``, then ``<run>.1.mcap``, ... written by a
    restarted recorder."""
    from irl.services.recordings import segments

    base = Path(cfg.recordings_dir) / f"{cfg.run_id}.mcap"
    return segments(base) if base.exists() else []


def reset(cfg: RunConfig) -> None:
    """A fresh run: no learner store, no recorder segments of an earlier run of this id."""
    shutil.rmtree(store_dir(cfg), ignore_errors=True)
    for p in run_files(cfg):
        p.unlink()


def read_transitions(path: Path) -> list[TransitionMsg]:
    """The store's transitions, in file order, the first of each step only. In the binary log,
    reading ends at a torn or damaged record; in a legacy JSON-lines file a damaged line is
    skipped."""
    return _first_of_each_step(_read_legacy(path) if path.suffix == ".jsonl"
                               else read_log(path).messages)


def _first_of_each_step(msgs: list[TransitionMsg]) -> list[TransitionMsg]:
    seen: set[int] = set()
    out = []
    for m in msgs:
        if m.step not in seen:
            seen.add(m.step)
            out.append(m)
    return out


def _read_legacy(path: Path) -> list[TransitionMsg]:
    out: list[TransitionMsg] = []
    if not path.exists():
        return out
    with open(path, "rb") as f:
        for line in f:
            try:
                out.append(TransitionMsg.model_validate_json(line))
            except ValidationError:
                continue
    return out


def write_checkpoint(path: Path, algo: Algorithm, *, lines: int, version_base: int,
                     seqs: dict[str, int], fsync: bool = False) -> None:
    """``algo.state_dict()`` and the header into ``path`` (services/archive.py: a temporary
    file, then renamed; with ``fsync`` the file is on the disk before it replaces the last,
    and the rename after: a power cut leaves the old checkpoint or the new one, never a torn
    one)."""
    write_archive(path, FORMAT, FORMAT_VERSION, {
        "algorithm": algo.name, "config": algo.cfg.model_dump(mode="json"),
        "lines": int(lines), "version_base": int(version_base),
        "seqs": {str(k): int(v) for k, v in seqs.items()}}, algo.state_dict(), fsync=fsync)


def read_checkpoint(path: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The header and arrays of an intact checkpoint of this format; else CheckpointError."""
    try:
        return read_archive(path, FORMAT, FORMAT_VERSION, {
            "algorithm": str, "lines": int, "version_base": int, "seqs": dict})
    except ArchiveError as e:
        raise CheckpointError(str(e)) from None


def restore_checkpoint(path: Path, header: dict[str, Any], arrays: dict[str, np.ndarray],
                       cfg: RunConfig) -> Checkpoint:
    """A fresh algorithm for ``cfg`` with the checkpoint's state; CheckpointError if the
    checkpoint is another algorithm's or does not fit cfg."""
    from irl.core.algorithms import make_algorithm
    from irl.core.plants import build_plant

    if header["algorithm"] != cfg.algorithm.name:
        raise CheckpointError(f"checkpoint {path}: saved by {header['algorithm']}, not by this "
                              f"run's algorithm {cfg.algorithm.name}")
    algo = make_algorithm(cfg, build_plant(cfg), 0)  # the seed is irrelevant: state overwritten
    try:
        algo.load_state_dict({**header["state"], **arrays})
    except (ValueError, TypeError, KeyError) as e:
        raise CheckpointError(f"checkpoint {path}: does not fit this run's config: "
                              f"{_line(e)}") from None
    return Checkpoint(algo, header["version_base"], header["lines"],
                      {str(k): int(v) for k, v in header["seqs"].items()})


def load_checkpoint(directory: Path, cfg: RunConfig) -> Checkpoint | None:
    """The checkpoint in a learner store ``directory``, for a run of ``cfg``; None if there is
    none, CheckpointError if it cannot be restored."""
    p = Path(directory) / CHECKPOINT
    if not p.exists():
        return None
    return restore_checkpoint(p, *read_checkpoint(p), cfg)


def _line(e: BaseException) -> str:
    return " ".join(str(e).split()) or type(e).__name__


class LearnerStore:
    def __init__(self, cfg: RunConfig) -> None:
        self.cfg = cfg
        self.dir = store_dir(cfg)
        self.restarted = self.dir.exists()
        self.dir.mkdir(parents=True, exist_ok=True)
        path, legacy = self.dir / TRANSITIONS, self.dir / LEGACY_TRANSITIONS
        if legacy.exists() and not path.exists():  # an older irl's store: into the binary form
            write_log(path, _first_of_each_step(_read_legacy(legacy)), cfg.plant.dt)
            legacy.unlink()
        fsync = cfg.persist.fsync_period_s
        # A torn last record is cut off first.
        self._log = TransitionLog(path, cfg.plant.dt, fsync_period_s=fsync)
        self.transitions = _first_of_each_step(self._log.messages)
        self.lines = len(self.transitions)  # records, once duplicates are rewritten away
        if self.lines != len(self._log.messages):  # duplicates: rewrite without them
            self._log.close()
            write_log(path, self.transitions, cfg.plant.dt)
            self._log = TransitionLog(path, cfg.plant.dt, fsync_period_s=fsync)

    def append(self, m: TransitionMsg) -> None:
        self._log.append(m)  # flushed: in the OS's hands, it survives the process's death
        self.lines += 1

    def sync_due(self) -> None:
        """From the learner's loop: the fsync of what was appended, once its period is up."""
        self._log.sync.due()

    @property
    def sync(self):
        return self._log.sync

    def checkpoint(self, algo: Algorithm, version_base: int, seqs: dict[str, int]) -> None:
        write_checkpoint(self.dir / CHECKPOINT, algo, lines=self.lines,
                         version_base=version_base, seqs=seqs,
                         fsync=self.cfg.persist.fsync_period_s is not None)

    def load_checkpoint(self, cfg: RunConfig | None = None) -> Checkpoint | None:
        """The store's checkpoint, for a run of ``cfg`` (the store's own run by default)."""
        return load_checkpoint(self.dir, cfg or self.cfg)

    def close(self) -> None:
        self._log.close()
