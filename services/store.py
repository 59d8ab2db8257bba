"""The learner's append-only store: what it needs to rebuild its database after a crash.

Layout, ``<recordings_dir>/<run_id>.learner/``:

* ``transitions.jsonl`` — every TransitionMsg the learner took into its database, the JSON as
  received, one per line, in the order learned; appended and flushed *before* the transition is
  learned. A line cut by a crash is dropped (the transition is in the run's MCAP).
* ``checkpoint.pt`` — ``torch.save`` of the whole algorithm object (actor, critic, database,
  random generator, reshuffler, intensity carry, counters) with the number of store lines it
  covers, the version base of a resumed run and the learner's publisher sequence numbers;
  written to a temporary file and renamed, so it is always whole.

The store's existence is what tells a (re)started learner that it is a restart: the launcher
removes it (``reset``) when it starts a fresh run.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from pydantic import ValidationError

from irl.core.config import RunConfig
from irl.messages import TransitionMsg


class CheckpointError(ValueError):
    """A checkpoint that cannot be restored (damaged, tampered, another algorithm's): one line."""


TRANSITIONS = "transitions.jsonl"
CHECKPOINT = "checkpoint.pt"


def store_dir(cfg: RunConfig) -> Path:
    return Path(cfg.recordings_dir) / f"{cfg.run_id}.learner"


def store_dir_of(recording: str | Path) -> Path:
    """The learner store beside a recording ``<run>.mcap``."""
    p = Path(recording)
    return p.with_name(p.name.removesuffix(".mcap") + ".learner")


def run_files(cfg: RunConfig) -> list[Path]:
    """The run's MCAP files in order: ``<run>.mcap``, then ``<run>.1.mcap``, ... written by a
    restarted recorder."""
    base = Path(cfg.recordings_dir) / f"{cfg.run_id}.mcap"
    out = [base] if base.exists() else []
    n = 1
    while (p := base.with_name(f"{cfg.run_id}.{n}.mcap")).exists():
        out.append(p)
        n += 1
    return out


def reset(cfg: RunConfig) -> None:
    """A fresh run: no learner store, no recorder segments of an earlier run of this id."""
    shutil.rmtree(store_dir(cfg), ignore_errors=True)
    for p in run_files(cfg):
        p.unlink()


def read_transitions(path: Path) -> list[TransitionMsg]:
    """The store's transitions, in file order, the first of each step only; a damaged line
    (a crash mid-write) is skipped."""
    out, seen = [], set()
    if not path.exists():
        return out
    with open(path, "rb") as f:
        for line in f:
            try:
                m = TransitionMsg.model_validate_json(line)
            except ValidationError:
                continue
            if m.step not in seen:
                seen.add(m.step)
                out.append(m)
    return out


def load_checkpoint(d: Path) -> dict | None:
    p = d / CHECKPOINT
    if not p.exists():
        return None
    import torch

    return torch.load(p, weights_only=False)


class LearnerStore:
    def __init__(self, cfg: RunConfig) -> None:
        self.dir = store_dir(cfg)
        self.restarted = self.dir.exists()
        self.dir.mkdir(parents=True, exist_ok=True)
        path = self.dir / TRANSITIONS
        if path.exists() and path.stat().st_size:  # cut a torn last line before appending
            data = path.read_bytes()
            keep = data.rfind(b"\n") + 1
            if keep != len(data):
                with open(path, "r+b") as f:
                    f.truncate(keep)
        self.transitions = read_transitions(path)
        self.lines = len(self.transitions)  # deduplicated count == lines after a rewrite
        if path.exists() and self.lines != _count_lines(path):  # duplicates: rewrite without
            tmp = path.with_suffix(".tmp")
            tmp.write_bytes(b"".join(m.model_dump_json().encode() + b"\n"
                                     for m in self.transitions))
            os.replace(tmp, path)
        self._f = open(path, "ab")  # noqa: SIM115 - closed in close()

    def append(self, payload: bytes) -> None:
        self._f.write(payload.rstrip(b"\n") + b"\n")
        self._f.flush()  # in the OS's hands: survives the process's death
        self.lines += 1

    def checkpoint(self, algo, version_base: int, seqs: dict[str, int]) -> None:
        import torch

        tmp = self.dir / (CHECKPOINT + ".tmp")
        torch.save({"algo": algo, "lines": self.lines, "version_base": version_base,
                    "seqs": dict(seqs)}, tmp)
        os.replace(tmp, self.dir / CHECKPOINT)

    def load_checkpoint(self) -> dict | None:
        return load_checkpoint(self.dir)

    def close(self) -> None:
        self._f.close()


def _count_lines(path: Path) -> int:
    with open(path, "rb") as f:
        return sum(1 for _ in f)
