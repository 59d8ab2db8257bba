"""Recorder process: writes every message of the run to one MCAP file, the bytes exactly as
they travelled, each channel under its model's JSON Schema (``jsonschema``/``json``), so the
file describes itself and opens in Foxglove. Chunks are flushed every FLUSH_PERIOD_S (and when
the bus is idle): a crash (kill -9) loses at most the last half second, and what reached the
disk reads as it is (``replay.load``) or copies to a finished file (``irl replay recover``).
A recorder restarted in a run whose file exists writes the next segment ``<run>.<n>.mcap``.

The learner's weights are written as ``record.weights_every`` says (``WeightsFilter``): in
lockstep every N-th version and the run's last, in realtime every version.

With ``record.view`` (the default) the file also holds the views' channels (``/scene``,
``/plant/series``, ``/learning_curve``; ``services/view.py``), derived here from the states,
actions and trial ends as they are recorded, so Foxglove plays the file back as the live view
shows the run.

With ``live.enabled`` (``irl launch --live``) the recorder also serves the live view
(``services/live.py``) from what it records: no other process subscribes to the control path's
topics for it.
"""

from __future__ import annotations

import contextlib
import json
import platform
import time
from pathlib import Path

from mcap.writer import CompressionType, Writer

from irl.core.config import RunConfig
from irl.core.seeding import derive_seeds
from irl.messages import TOPICS, PolicyWeights, TransitionMsg, key, topic_of
from irl.services.bus import Bus, Inbox
from irl.services.process import Fsync, StopFlag, raise_priority, setup_logging
from irl.services.view import VIEW_CHANNELS, RunView

FLUSH_PERIOD_S = 0.5
DRAIN_MAX_S = 2.0  # after the stop request, record what is still in flight for at most this


def recording_path(cfg: RunConfig) -> Path:
    return Path(cfg.recordings_dir) / f"{cfg.run_id}.mcap"


def segment_path(cfg: RunConfig) -> Path:
    """Where this recorder writes: ``<run>.mcap``, or, restarted after a crash (the file is
    there: a fresh launch removes it first), the next ``<run>.<n>.mcap``, never over a file."""
    from irl.services.store import run_files

    files = run_files(cfg)
    base = recording_path(cfg)
    return base.with_name(f"{cfg.run_id}.{len(files)}.mcap") if files else base


def versions() -> dict[str, str]:
    import importlib.metadata as md

    out = {"python": platform.python_version()}
    for dist in ("intensive-rl", "eclipse-zenoh", "mcap", "numpy", "torch", "pydantic"):
        with contextlib.suppress(md.PackageNotFoundError):
            out[dist] = md.version(dist)
    return out


class McapRecording:
    """One run's MCAP writer with a channel per topic registered up front."""

    def __init__(self, path: Path, cfg: RunConfig) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.f = open(path, "wb")  # noqa: SIM115 - closed in finish()
        self.w = Writer(self.f, compression=CompressionType.ZSTD)
        self.w.start(profile="", library="intensive-rl")
        self.channels: dict[str, int] = {}
        for suffix, topic in TOPICS.items():
            schema = self.w.register_schema(
                name=f"irl.{topic.model.__name__}", encoding="jsonschema",
                data=json.dumps(topic.model.model_json_schema()).encode(),
            )
            self.channels[key(cfg.run_id, suffix)] = self.w.register_channel(
                topic=key(cfg.run_id, suffix), message_encoding="json", schema_id=schema,
            )
        self.view = RunView(cfg) if cfg.record.view else None
        for vc in VIEW_CHANNELS if self.view else ():
            schema = self.w.register_schema(name=vc.schema_name, encoding=vc.schema_encoding,
                                            data=vc.schema_data)
            self.channels[vc.topic] = self.w.register_channel(
                topic=vc.topic, message_encoding=vc.message_encoding, schema_id=schema)
        self.seq: dict[int, int] = {}
        self.count = 0
        self.last_flush = time.monotonic()
        self._flushed = 0  # messages in the chunks written so far
        self.sync = Fsync(self.f, cfg.record.fsync_period_s)  # to the disk within its period

    def write(self, key_expr: str, payload: bytes, publish_ns: int) -> None:
        ch = self.channels[key_expr]
        n = self.seq.get(ch, 0)
        self.seq[ch] = n + 1
        self.w.add_message(ch, log_time=time.time_ns(), data=payload,
                           publish_time=publish_ns, sequence=n)
        self.count += 1
        if time.monotonic() - self.last_flush >= FLUSH_PERIOD_S:
            self.flush()

    def write_view(self, msg, publish_ns: int) -> list[tuple[str, bytes]] | None:
        """The view channels' messages that ``msg`` gives, stamped as ``msg`` travelled, and
        returned (for the live view); None without ``record.view``."""
        if self.view is None:
            return None
        try:
            out = self.view.feed(msg, publish_ns)
        except (IndexError, TypeError, ValueError):
            # A message valid by its schema that no view can draw (a foreign publisher's
            # wrong-shape state): recorded as it came, not drawn; it must not end the run.
            return []
        for topic, data in out:
            self.write(topic, data, publish_ns)
        return out

    def flush(self) -> None:
        self.w.flush()
        self.last_flush = time.monotonic()
        if self.count > self._flushed:  # a chunk went to the file (an empty one is not written)
            self._flushed = self.count
            self.sync.written()

    def finish(self) -> None:
        self.w.finish()
        self.sync.written()
        self.sync.due(force=True)
        self.f.close()


class WeightsFilter:
    """Which PolicyWeights go to the file. Lockstep: version 0, every ``weights_every``-th and
    the newest at the end (held back, written by ``finish``); a replay relearns the versions
    between, bit for bit. Realtime: all of them."""

    def __init__(self, cfg: RunConfig) -> None:
        self.every = cfg.record.weights_every if cfg.clock == "lockstep" else 1
        self.held: tuple[str, bytes, int] | None = None  # the newest version not written

    def keep(self, key_expr: str, payload: bytes, msg, publish_ns: int) -> bool:
        """Whether to write this message now; a skipped version is held as the newest."""
        if not isinstance(msg, PolicyWeights):
            return True
        if msg.version % self.every == 0:
            self.held = None  # a newer version is written: nothing left to write at the end
            return True
        self.held = (key_expr, payload, publish_ns)
        return False

    def finish(self, rec: McapRecording) -> None:
        if self.held is not None:
            rec.write(*self.held)
            self.held = None


class TransitionGaps:
    """Transitions that did not reach us (a restart, our host cut off from the router past
    Zenoh's lease) are asked of the explorer again (``Bus.serve_recent``: it keeps its last
    ones) and recorded late, so the file keeps the transitions the learner learned. Found by
    the explorer's ``seq``: a jump past the last one seen is a gap; a smaller one a restarted
    explorer, whose seq starts again at 0. A restarted recorder starts from the last seq of
    the run's earlier files."""

    def __init__(self, cfg: RunConfig, bus: Bus, inbox: Inbox, log) -> None:
        self.cfg, self.bus, self.inbox, self.log = cfg, bus, inbox, log
        self.last = -1
        from irl.services.recordings import iter_messages
        from irl.services.store import run_files

        for path in run_files(cfg)[:-1]:  # the earlier segments, not the one we write
            for _t, m in iter_messages(path, {"explorer/transition"}, whole_run=False):
                self.last = max(self.last, m.seq)

    def missed(self, msg) -> list[tuple[bytes, TransitionMsg]]:
        """The transitions between the last one seen and ``msg``, as the explorer still has
        them, validated like any received message."""
        if not isinstance(msg, TransitionMsg):
            return []
        lo = self.last + 1
        if msg.seq < lo:  # sent twice, or a restarted explorer's seq from 0 again
            if msg.seq == 0:
                self.last = 0
            return []
        self.last = msg.seq
        if msg.seq == lo:  # the next one: no gap
            return []
        out = []
        for payload in self.bus.get_range("explorer/transition", lo, msg.seq):
            m = self.inbox.decode(payload, TransitionMsg, self.cfg.run_id)
            if m is not None and lo <= m.seq < msg.seq:
                out.append((payload, m))
        self.log.info("transitions seq %d..%d had not arrived: %d recorded from the "
                      "explorer", lo, msg.seq - 1, len(out))
        return sorted(out, key=lambda pm: pm[1].seq)


def run(cfg: RunConfig) -> None:
    log = setup_logging("recorder")
    stop = StopFlag()
    if cfg.clock == "realtime":
        # Above other work, below control: states and actions go to the recorder too, with
        # congestion control BLOCK, so a recorder starved of CPU would hold up the explorer's
        # and the plant's publications (one 98 ms explorer stall in a 10-minute loaded run).
        raise_priority(log, -5)
    bus = Bus(cfg, "recorder")
    inbox = bus.subscribe("**")
    path = segment_path(cfg)
    rec = McapRecording(path, cfg)
    weights = WeightsFilter(cfg)
    gaps = TransitionGaps(cfg, bus, inbox, log)
    live = None
    if cfg.live.enabled:
        from irl.services.live import LiveView, start_low

        lc = cfg.live
        live = start_low(lambda: LiveView(cfg, lc.host, lc.port, lc.web_port))
    seeds = derive_seeds(cfg.seed)
    rec.w.add_metadata("run", {"config": cfg.model_dump_json(), "seeds": json.dumps(seeds),
                               "versions": json.dumps(versions())})
    bus.declare_alive()
    # The run metadata as a message too, so a bus viewer sees it; recorded like any other.
    bus.publish("recorder/meta", 0.0, config=cfg.model_dump(mode="json"), seeds=seeds,
                versions=versions())
    log.info("recording to %s", path)
    last_valid = time.monotonic()  # a flood of rejected messages does not keep us draining
    stopping = 0.0
    try:
        while True:
            item = inbox.get_raw(timeout=0.1)
            if item is not None:
                k, payload = item
                if k not in rec.channels:  # a topic of ours, but not of this run's key layout
                    inbox.reject(f"unknown topic {k}")
                # Only valid messages of this run are recorded (the learner rebuilds from the
                # file, viewers read it): the bytes as they travelled, under their schema.
                elif (msg := inbox.decode(payload, topic_of(k).model, cfg.run_id)) is not None:
                    for late, m in gaps.missed(msg):
                        rec.write(k, late, int(m.wall_time * 1e9))
                    publish_ns = int(msg.wall_time * 1e9)
                    if weights.keep(k, payload, msg, publish_ns):
                        rec.write(k, payload, publish_ns)
                    views = rec.write_view(msg, publish_ns)
                    if live is not None:
                        live.feed(k, payload, msg, publish_ns, views)
                    last_valid = time.monotonic()
            if rec.count and time.monotonic() - rec.last_flush >= FLUSH_PERIOD_S:
                rec.flush()
            rec.sync.due()
            # Drain: after the stop request, record while messages come; stop once none has
            # come for a moment, or after DRAIN_MAX_S (a foreign publisher must not keep us).
            if stop():
                now = time.monotonic()
                stopping = stopping or now
                if item is None and now - max(last_valid, stopping) > 0.3:
                    break
                if now - stopping > DRAIN_MAX_S:
                    break
    finally:
        weights.finish(rec)
        rec.finish()
        if live is not None:
            live.close()
        bus.close()
        log.info("wrote %d messages to %s", rec.count, path)
        log.info("file: %s", rec.sync)
