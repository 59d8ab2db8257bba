"""Zenoh plumbing shared by every process: sessions, publishers with sequence numbers,
non-blocking subscriber inboxes that validate what they receive, liveliness tokens and their
watchers, and the newest value of a topic served to late joiners.

Callbacks only put raw bytes (or a liveliness change) on a queue, or reply with bytes already
held: they never block. Parsing and validation happen in the consumer's thread, where a
rejected message is counted and logged once per kind.

Fault detection uses the liveliness tokens: a process's token disappears within milliseconds
of its death (the kernel closes its loopback TCP links, Zenoh drops the peer's declarations;
measured 3-5 ms after kill -9), and ``Liveness`` sees that as a DELETE sample.
"""

from __future__ import annotations

import json
import logging
import os
import queue
import re
import time
from collections import Counter, deque
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import zenoh
from pydantic import BaseModel, ValidationError

from irl.core.config import ConfigError, RunConfig
from irl.messages import PROCESSES, TOPICS, alive_key, key, topic_of

log = logging.getLogger(__name__)
M = TypeVar("M", bound=BaseModel)

MAX_PAYLOAD = 1 << 20  # bytes; larger payloads are rejected unread
REJECT_LOG_PERIOD_S = 10.0  # a rejection kind is logged at first, then at most this often


def zenoh_config_source(cfg: RunConfig, process: str) -> tuple[str, str] | None:
    """(config field, file) that gives ``process`` its Zenoh config, or None for the embedded
    default. Order: ``zenoh.configs.<process>``, then ``<zenoh.config_dir>/<process>.json5``,
    then ``zenoh.config_file`` (for every process). A config_dir without the process's file and
    no config_file to fall back on is an error, not a silent embedded default."""
    z = cfg.zenoh
    if process in z.configs:
        return f"zenoh.configs.{process}", z.configs[process]
    if z.config_dir:
        path = Path(z.config_dir) / f"{process}.json5"
        if path.exists() or not z.config_file:
            return "zenoh.config_dir", str(path)
    if z.config_file:
        return "zenoh.config_file", z.config_file
    return None


def check_zenoh_configs(cfg: RunConfig, processes=PROCESSES) -> None:
    """Every file the processes will use exists and parses; else ConfigError naming the field
    (one line). Called before any process starts."""

    d = cfg.zenoh.config_dir
    if d and not Path(d).is_dir():
        raise ConfigError(f"config field zenoh.config_dir: {d} is not a directory")
    for process in processes:
        src = zenoh_config_source(cfg, process)
        if src is None:
            continue
        field, path = src
        if not Path(path).is_file():
            raise ConfigError(f"config field {field}: no Zenoh config file {path} ({process})")
        try:
            zenoh.Config.from_file(path)
        except Exception as e:  # zenoh raises ZError with a multi-line message
            why = re.sub(r" at /\S+", "", " ".join(str(e).split()))[:200]
            raise ConfigError(f"config field {field}: {path} is not a valid Zenoh config: {why}") \
                from None


# Pairs of processes that exchange nothing: no link between them in the embedded mesh, so one's
# start-up and death never reach the other's Zenoh runtime. The plant hears nothing from the
# learner and tells it nothing (transitions come from the explorer): control does not wait on
# a restarting learner's joining the mesh (docs/reliability.md, "The learner-kill miss").
UNLINKED = {frozenset({"plant", "learner"})}


def mesh_peers(process: str) -> list[str]:
    """The processes ``process`` links to in the embedded mesh: all the others but the
    ``UNLINKED``."""
    return [p for p in PROCESSES if p != process and frozenset({p, process}) not in UNLINKED]


def mesh_settings(process: str, endpoint: Callable[[str], str]) -> dict[str, Any]:
    """The embedded mesh's Zenoh settings for ``process``, as config paths and values, with
    ``endpoint(p)`` the locator process ``p`` listens on: peer mode, a mesh of every pair but
    the ``UNLINKED`` (no gossip, which would link those too), no multicast scouting, no
    router."""
    return {
        "mode": "peer",
        "listen/endpoints": [endpoint(process)],
        "connect/endpoints": [endpoint(p) for p in mesh_peers(process)],
        "scouting/multicast/enabled": False,
        "scouting/gossip/enabled": False,
        # Peers start one after another: retry unreachable ones quickly, not after seconds.
        "connect/retry": {"period_init_ms": 100, "period_max_ms": 1000},
    }


def zenoh_config(cfg: RunConfig, process: str) -> zenoh.Config:
    """The process's config file (see zenoh_config_source), or the embedded default: the
    ``mesh_settings`` over explicit loopback TCP endpoints."""
    src = zenoh_config_source(cfg, process)
    if src is not None:
        return zenoh.Config.from_file(src[1])
    z = cfg.zenoh
    conf = zenoh.Config()
    settings = mesh_settings(
        process, lambda p: f"tcp/{z.host}:{z.base_port + PROCESSES.index(p)}")
    for path, value in settings.items():
        conf.insert_json5(path, json.dumps(value))
    return conf


# The control topics: Zenoh priority REAL_TIME and express (``zenoh.control_qos``).
CONTROL_TOPICS = ("plant/state", "explorer/action")
# The messages of a lockstep step, each waited for in turn: plant -> explorer -> learner ->
# explorer -> plant. Express (not batched) in lockstep, at their own priority.
LOCKSTEP_PATH = (*CONTROL_TOPICS, "explorer/transition", "learner/weights")


class Inbox:
    """A subscriber's queue of (key, bytes, encoding), checked and decoded on the consumer's
    side: the callback only enqueues."""

    def __init__(self) -> None:
        self.q: queue.SimpleQueue[tuple[str, bytes, str]] = queue.SimpleQueue()
        self.rejected: Counter[str] = Counter()
        self._logged_at: dict[str, tuple[float, int]] = {}  # kind -> (time, count) last logged

    def callback(self, sample: zenoh.Sample) -> None:
        self.q.put((str(sample.key_expr), sample.payload.to_bytes(), str(sample.encoding)))

    def get_raw(self, timeout: float | None) -> tuple[str, bytes] | None:
        """Next (key, payload) of a known topic in its current schema version; samples of an
        unknown topic, or of another schema or version, are counted and skipped."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            try:
                item = self.q.get(timeout=left) if left != 0 else self.q.get_nowait()
            except queue.Empty:
                return None
            k, payload, encoding = item
            topic = topic_of(k)
            if topic is None:
                self.reject(f"unknown topic {k}")
            elif encoding != topic.encoding:
                self.reject(f"unknown schema or version {encoding!r} on {topic.suffix}")
            else:
                return k, payload

    def wait_warm(self, seconds: float) -> bool:
        """Poll for up to ``seconds`` until something is queued, without going to sleep: a
        thread blocked on the queue wakes from a halted vCPU late (~0.5 ms here, more on a
        busy host). ``os.sched_yield`` between looks releases the GIL, so Zenoh's callback
        thread hands a sample over at once (a pure Python spin would hold it for the switch
        interval, 5 ms), and gives the core to a thread of the same priority that wants it
        (Zenoh's receiving thread, under SCHED_FIFO). True when something is queued."""
        t_end = time.monotonic() + seconds
        while self.q.empty():
            if time.monotonic() >= t_end:
                return False
            os.sched_yield()
        return True

    def get(self, model: type[M], run_id: str, timeout: float | None) -> M | None:
        """Next valid message, or None on time-out. Invalid ones are counted and skipped."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            item = self.get_raw(left)
            if item is None:
                return None
            msg = self.decode(item[1], model, run_id)
            if msg is not None:
                return msg

    def decode(self, payload: bytes, model: type[M], run_id: str) -> M | None:
        if len(payload) > MAX_PAYLOAD:
            return self.reject("oversized")
        try:
            msg = model.model_validate_json(payload)
        except ValidationError as e:
            return self.reject(f"invalid {model.__name__}: {e.errors()[0]['type']}")
        if getattr(msg, "run_id", run_id) != run_id:
            return self.reject("wrong run id")
        return msg

    def reject(self, kind: str) -> None:
        """Count a rejected message; log its kind at first, then at most every
        REJECT_LOG_PERIOD_S with the count since (a flood never floods the log)."""
        self.rejected[kind] += 1
        now, n = time.monotonic(), self.rejected[kind]
        last = self._logged_at.get(kind)
        if last is None:
            log.warning("rejected a message: %s", kind)
            self._logged_at[kind] = (now, n)
        elif now - last[0] >= REJECT_LOG_PERIOD_S:
            log.warning("rejected %d more messages: %s (%d in all)", n - last[1], kind, n)
            self._logged_at[kind] = (now, n)
        return None


class Liveness:
    """Which processes of the run hold a liveliness token, from a liveliness subscriber with
    history (the tokens already there are reported first). The callback only queues the
    change; ``poll`` applies them in the consumer's thread."""

    def __init__(self) -> None:
        self.q: queue.SimpleQueue[tuple[str, bool, float]] = queue.SimpleQueue()
        self.alive: set[str] = set()
        self.lost_at: dict[str, float] = {}  # monotonic time each process's token last went
        self.up_at: dict[str, float] = {}  # ... and last came

    def callback(self, sample: zenoh.Sample) -> None:
        name = str(sample.key_expr).rsplit("/", 1)[-1]
        self.q.put((name, sample.kind == zenoh.SampleKind.PUT, time.monotonic()))

    def poll(self) -> list[tuple[str, bool]]:
        """Apply queued changes; returns them, (process, alive) in order of arrival."""
        out = []
        while True:
            try:
                name, up, t = self.q.get_nowait()
            except queue.Empty:
                return out
            if up:
                self.alive.add(name)
                self.up_at[name] = t
            else:
                self.alive.discard(name)
                self.lost_at[name] = t
            out.append((name, up))

    def is_alive(self, process: str) -> bool:
        self.poll()
        return process in self.alive


class Bus:
    def __init__(self, cfg: RunConfig, process: str) -> None:
        self.cfg, self.process, self.run_id = cfg, process, cfg.run_id
        self.session = zenoh.open(zenoh_config(cfg, process))
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._seq: Counter[str] = Counter()
        self._subs: list[zenoh.Subscriber] = []
        self._token: zenoh.LivelinessToken | None = None
        self._last: dict[str, bytes] = {}  # newest payload of each topic served by serve_latest
        self._recent: dict[str, deque[tuple[int, bytes]]] = {}  # of topics by serve_recent
        self._queryables: list[zenoh.Queryable] = []

    # -- publishing -------------------------------------------------------------------------
    def sequence_numbers(self) -> dict[str, int]:
        """The next ``seq`` of each topic this process publishes (for a checkpoint)."""
        return dict(self._seq)

    def continue_sequences(self, seqs: dict[str, int]) -> None:
        """Continue each topic's sequence at ``seqs[topic]`` at least (a restarted process
        carries on after what its predecessor published; never goes back)."""
        for suffix, n in seqs.items():
            self._seq[suffix] = max(self._seq[suffix], int(n))

    def publish(self, suffix: str, plant_time: float, *, wall_time: float | None = None,
                **fields) -> BaseModel:
        """Build the topic's model with a fresh header (stamped now, or at ``wall_time`` for
        a message held back), send its JSON; returns the message."""
        topic = TOPICS[suffix]
        msg = topic.model(
            run_id=self.run_id, seq=self._seq[suffix], plant_time=plant_time,
            wall_time=time.time() if wall_time is None else wall_time, **fields,
        )
        self._seq[suffix] += 1
        payload = msg.model_dump_json().encode()
        if (recent := self._recent.get(suffix)) is not None:
            recent.append((msg.seq, payload))
        self.put(suffix, payload)
        return msg

    def put(self, suffix: str, payload: bytes) -> None:
        pub = self._pubs.get(suffix)
        if pub is None:
            realtime = self.cfg.zenoh.control_qos and suffix in CONTROL_TOPICS
            # A lockstep step waits for each of its four messages in turn: batching any of
            # them (Zenoh's default) holds the whole step up (1.7x RAWC steps/s without).
            express = realtime or (self.cfg.zenoh.control_qos and self.cfg.clock == "lockstep"
                                   and suffix in LOCKSTEP_PATH)
            pub = self.session.declare_publisher(
                key(self.run_id, suffix),
                congestion_control=zenoh.CongestionControl.BLOCK,
                priority=zenoh.Priority.REAL_TIME if realtime else zenoh.Priority.DATA,
                express=express,
                encoding=zenoh.Encoding.APPLICATION_JSON.with_schema(TOPICS[suffix].schema),
            )
            self._pubs[suffix] = pub
        if suffix in self._last:
            self._last[suffix] = payload
        pub.put(payload)

    def serve_latest(self, suffix: str) -> None:
        """Answer queries on the topic's key with its newest payload, so a process that starts
        (or restarts) later gets it at once (``get_latest``) instead of waiting for the next."""
        self._last.setdefault(suffix, b"")
        k = key(self.run_id, suffix)

        enc = zenoh.Encoding.APPLICATION_JSON.with_schema(TOPICS[suffix].schema)

        def reply(query: zenoh.Query) -> None:  # bytes already held: nothing blocks here
            if payload := self._last.get(suffix):
                query.reply(k, payload, encoding=enc)

        self._queryables.append(self.session.declare_queryable(k, reply))

    def serve_recent(self, suffix: str, keep: int) -> None:
        """Keep the last ``keep`` messages this process publishes on the topic and answer a
        query for a range of their sequence numbers (``<key>?from=A;to=B``, B excluded), so a
        subscriber that missed some (a cut link, a lease that expired) can ask again
        (``get_range``)."""
        recent = self._recent[suffix] = deque(maxlen=keep)
        k = key(self.run_id, suffix)
        enc = zenoh.Encoding.APPLICATION_JSON.with_schema(TOPICS[suffix].schema)

        def reply(query: zenoh.Query) -> None:  # bytes already held: nothing blocks here
            try:
                lo, hi = int(query.parameters.get("from")), int(query.parameters.get("to"))
            except (TypeError, ValueError):
                return  # not a range query (a foreign or malformed one): no answer
            for seq, payload in list(recent):  # a copy: the publisher appends meanwhile
                if lo <= seq < hi:
                    query.reply(k, payload, encoding=enc)

        self._queryables.append(self.session.declare_queryable(k, reply))

    def get_range(self, suffix: str, lo: int, hi: int, timeout: float = 2.0) -> list[bytes]:
        """The payloads with seq in [lo, hi) that another process's ``serve_recent`` still
        holds, of the topic's schema and version (to be validated as any received message)."""
        out = []
        # Every reply has the same key: Zenoh's default consolidation would keep one of them.
        for r in self.session.get(f"{key(self.run_id, suffix)}?from={lo};to={hi}",
                                  consolidation=zenoh.ConsolidationMode.NONE, timeout=timeout):
            if r.ok is not None and str(r.ok.encoding) == TOPICS[suffix].encoding:
                out.append(r.ok.payload.to_bytes())
        return out

    def get_latest(self, suffix: str, timeout: float = 1.0) -> bytes | None:
        """The newest payload of a topic served by another process's ``serve_latest``."""
        for r in self.session.get(key(self.run_id, suffix), timeout=timeout):
            # the same schema and version check as a subscriber's (Inbox.get_raw)
            if r.ok is not None and str(r.ok.encoding) == TOPICS[suffix].encoding:
                return r.ok.payload.to_bytes()
        return None

    # -- subscribing ------------------------------------------------------------------------
    def subscribe(self, suffix: str) -> Inbox:
        """Inbox for ``<process>/<topic>`` of this run, or ``**`` for everything of the run."""
        inbox = Inbox()
        expr = f"irl/{self.run_id}/**" if suffix == "**" else key(self.run_id, suffix)
        self._subs.append(self.session.declare_subscriber(expr, inbox.callback))
        return inbox

    # -- liveliness -------------------------------------------------------------------------
    def declare_alive(self) -> None:
        """Announce readiness: call after every subscriber is declared."""
        self._token = self.session.liveliness().declare_token(alive_key(self.run_id, self.process))

    def watch_alive(self) -> Liveness:
        """A ``Liveness`` kept up to date by a liveliness subscriber on this run's tokens."""
        live = Liveness()
        self._subs.append(self.session.liveliness().declare_subscriber(
            alive_key(self.run_id), live.callback, history=True))
        return live

    def alive(self) -> set[str]:
        replies = self.session.liveliness().get(alive_key(self.run_id), timeout=1.0)
        return {str(r.ok.key_expr).rsplit("/", 1)[-1] for r in replies if r.ok is not None}

    def wait_alive(self, processes, timeout: float = 30.0, stop=lambda: False) -> bool:
        want = set(processes)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not stop():
            if want <= self.alive():
                time.sleep(0.05)  # let subscriber declarations settle on every link
                return True
            time.sleep(0.05)
        return False

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        for p in self._pubs.values():
            p.undeclare()
        for q in self._queryables:
            q.undeclare()
        if self._token is not None:
            self._token.undeclare()
        self.session.close()
