"""Reading MCAP recordings of a run: their config, channels, counts, trials and messages,
decoded with the shared models. The learner reads its run's recording through this after a
restart and to resume; the replay tools (``irl.tools.replay``) read every file through it.

A run whose recorder was restarted is a set of files, ``<run>.mcap`` then ``<run>.1.mcap``,
``<run>.2.mcap``, ... (``services/recorder.py``); given the first, ``load`` and
``iter_messages`` read the set as one recording, in order."""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader
from pydantic import ValidationError

from irl.messages import TrialEvent, topic_of


class RecordingError(ValueError):
    """Not an MCAP recording of an irl run (or a bad request about one): a one-line error."""


def segments(path: str | Path) -> list[Path]:
    """The files of the recording that starts at ``path``: ``path``, then the later segments
    a restarted recorder wrote beside it (``<stem>.1.mcap``, ...). A later segment given
    itself is read alone."""
    path = Path(path)
    out = [path]
    n = 1
    while (p := path.with_name(f"{path.name.removesuffix('.mcap')}.{n}.mcap")).exists():
        out.append(p)
        n += 1
    return out


@dataclass
class Recording:
    path: Path
    segments: list[Path] = field(default_factory=list)  # path and the later files of the run
    config: dict = field(default_factory=dict)
    seeds: dict = field(default_factory=dict)
    channels: dict[str, str] = field(default_factory=dict)  # topic -> schema name
    counts: Counter = field(default_factory=Counter)
    trials: list[TrialEvent] = field(default_factory=list)  # end events, in order

    @property
    def rewards(self) -> list[float]:
        return [t.total_reward for t in self.trials]

    @property
    def steps(self) -> list[int]:
        return [t.steps for t in self.trials]


def raw_messages(f):
    """(schema, channel, message) in file order; an unfinished file (a crashed recorder: no
    summary or footer) is read record by record as far as it is intact."""
    try:
        yield from make_reader(f).iter_messages()
    except McapError:
        f.seek(0)
        try:
            yield from NonSeekingReader(f).iter_messages(log_time_order=False)
        except Exception:  # any damage in the tail (short read, bad chunk) ends the read
            return


def raw_run_messages(path: str | Path):
    """``raw_messages`` of every segment of the recording at ``path``, in order."""
    for p in segments(path):
        with open(p, "rb") as f:
            yield from raw_messages(f)


def iter_messages(path: Path, topics: set[str] | None = None, *, whole_run: bool = True):
    """(topic, model instance) for every message, decoded with the shared models; of every
    segment of the run (``whole_run``) or of this one file."""
    for _schema, channel, message in (raw_run_messages(path) if whole_run
                                      else _raw_file_messages(path)):
        t = topic_of(channel.topic)
        if t is None or (topics is not None and t.suffix not in topics):
            continue
        try:
            yield t.suffix, t.model.model_validate_json(message.data)
        except ValidationError:  # not a message of ours (the recorder validates: none)
            continue


def _raw_file_messages(path: str | Path):
    with open(path, "rb") as f:
        yield from raw_messages(f)


def load(path: str | Path, *, whole_run: bool = True) -> Recording:
    """The recording at ``path``, its later segments included (``whole_run``; else this one
    file): the config of the first file that has one, every segment's channels, counts and
    trials, in order."""
    path = Path(path)
    rec = Recording(path, segments(path) if whole_run else [path])
    for p in rec.segments:
        part = _load_file(p)
        if not rec.config:
            rec.config, rec.seeds = part.config, part.seeds
        for topic, schema in part.channels.items():
            rec.channels.setdefault(topic, schema)
        rec.counts.update(part.counts)
        rec.trials.extend(part.trials)
    return rec


def _load_file(path: Path) -> Recording:
    rec = Recording(path, [path])
    with open(path, "rb") as f:
        reader = make_reader(f)
        try:
            for meta in reader.iter_metadata():
                if meta.name == "run":
                    rec.config = json.loads(meta.metadata["config"])
                    rec.seeds = json.loads(meta.metadata["seeds"])
            summary = reader.get_summary()
        except McapError:  # unfinished: counts and config come from the messages below
            summary = None
        if summary is not None:
            schemas = summary.schemas
            for ch in summary.channels.values():
                rec.channels[ch.topic] = schemas[ch.schema_id].name if ch.schema_id else ""
            if summary.statistics:
                for ch_id, n in summary.statistics.channel_message_counts.items():
                    rec.counts[summary.channels[ch_id].topic] = n
    if summary is None:  # unfinished: every channel's messages counted as they are read
        with open(path, "rb") as f:
            for schema, channel, _message in raw_messages(f):
                rec.counts[channel.topic] += 1
                rec.channels.setdefault(channel.topic, schema.name if schema else "")
    for suffix, msg in iter_messages(path, None if summary is None else {"plant/trial"},
                                     whole_run=False):
        if summary is None and suffix == "recorder/meta":
            rec.config, rec.seeds = msg.config, msg.seeds
        if suffix == "plant/trial" and msg.kind == "end":
            rec.trials.append(msg)
    return rec


MCAP_MAGIC = b"\x89MCAP0\r\n"  # the first 8 bytes of every MCAP file


def check_header(path: str | Path) -> Path:
    """``path`` if it is a file that starts as an MCAP file does, else a one-line error. Cheap:
    the commands that import torch before reading a recording call it first."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no such recording: {path}")
    why = None
    if not path.is_file():
        why = "not a file"
    else:
        try:
            with open(path, "rb") as f:
                head = f.read(len(MCAP_MAGIC))
        except OSError as e:  # unreadable (permissions, I/O)
            head, why = None, e.strerror
        if head is not None and head != MCAP_MAGIC:
            why = "an empty file" if not head else "no MCAP header"
    if why is not None:
        raise RecordingError(f"{path} is not a readable MCAP recording: {why}")
    return path


def check_recording(path: str | Path) -> Recording:
    """The recording at ``path``, or a one-line error: missing, not an MCAP file, or not a
    recording of an irl run."""
    path = check_header(path)
    try:
        rec = load(path)
    except Exception as e:
        raise RecordingError(f"{path} is not a readable MCAP recording: {e}") from None
    if not rec.config or not any(topic_of(t) for t in rec.channels):
        raise RecordingError(f"{path} is not a recording of an irl run "
                            "(no run config or irl topics)")
    return rec
