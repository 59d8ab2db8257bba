"""Zenoh plumbing shared by every process: sessions, publishers with sequence numbers,
non-blocking subscriber inboxes that validate what they receive, liveliness tokens.

Callbacks only put raw bytes on a queue (never block in a Zenoh callback); parsing and
validation happen in the consumer's thread, where a rejected message is counted and logged
once per kind.
"""

from __future__ import annotations

import json
import logging
import queue
import re
import time
from collections import Counter
from pathlib import Path
from typing import TypeVar

import zenoh
from pydantic import BaseModel, ValidationError

from core.config import RunConfig
from messages import TOPICS, alive_key, key

log = logging.getLogger(__name__)
M = TypeVar("M", bound=BaseModel)

# Port offsets of the embedded peer mesh: one listening endpoint per process.
PROCESSES = ("recorder", "learner", "explorer", "plant", "launcher")
MAX_PAYLOAD = 1 << 20  # bytes; larger payloads are rejected unread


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
    from services.profiles import ConfigError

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


def zenoh_config(cfg: RunConfig, process: str) -> zenoh.Config:
    """The process's config file (see zenoh_config_source), or the embedded default: peer
    mode, explicit loopback TCP endpoints, full mesh, no multicast scouting, no router."""
    src = zenoh_config_source(cfg, process)
    if src is not None:
        return zenoh.Config.from_file(src[1])
    z = cfg.zenoh
    mine = PROCESSES.index(process)
    endpoint = [f"tcp/{z.host}:{z.base_port + i}" for i in range(len(PROCESSES))]
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", json.dumps([endpoint[mine]]))
    conf.insert_json5(
        "connect/endpoints", json.dumps([e for i, e in enumerate(endpoint) if i != mine])
    )
    conf.insert_json5("scouting/multicast/enabled", "false")
    # Peers start one after another: retry unreachable ones quickly instead of after seconds.
    conf.insert_json5("connect/retry", '{"period_init_ms": 100, "period_max_ms": 1000}')
    return conf


class Inbox:
    """A subscriber's queue of (key, bytes), decoded on the consumer's side."""

    def __init__(self) -> None:
        self.q: queue.SimpleQueue[tuple[str, bytes]] = queue.SimpleQueue()
        self.rejected: Counter[str] = Counter()

    def callback(self, sample: zenoh.Sample) -> None:
        self.q.put((str(sample.key_expr), sample.payload.to_bytes()))

    def get_raw(self, timeout: float | None) -> tuple[str, bytes] | None:
        try:
            return self.q.get(timeout=timeout) if timeout != 0 else self.q.get_nowait()
        except queue.Empty:
            return None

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
        if self.rejected[kind] == 0:
            log.warning("rejected a message: %s (further ones counted, not logged)", kind)
        self.rejected[kind] += 1
        return None


class Bus:
    def __init__(self, cfg: RunConfig, process: str) -> None:
        self.cfg, self.process, self.run_id = cfg, process, cfg.run_id
        self.session = zenoh.open(zenoh_config(cfg, process))
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._seq: Counter[str] = Counter()
        self._subs: list[zenoh.Subscriber] = []
        self._token: zenoh.LivelinessToken | None = None

    # -- publishing -------------------------------------------------------------------------
    def publish(self, suffix: str, plant_time: float, **fields) -> BaseModel:
        """Build the topic's model with a fresh header, send its JSON; returns the message."""
        topic = TOPICS[suffix]
        msg = topic.model(
            run_id=self.run_id, seq=self._seq[suffix], plant_time=plant_time,
            wall_time=time.time(), **fields,
        )
        self._seq[suffix] += 1
        self.put(suffix, msg.model_dump_json().encode())
        return msg

    def put(self, suffix: str, payload: bytes) -> None:
        pub = self._pubs.get(suffix)
        if pub is None:
            realtime = suffix in ("plant/state", "explorer/action")
            pub = self.session.declare_publisher(
                key(self.run_id, suffix),
                congestion_control=zenoh.CongestionControl.BLOCK,
                priority=zenoh.Priority.REAL_TIME if realtime else zenoh.Priority.DATA,
                express=realtime,
            )
            self._pubs[suffix] = pub
        pub.put(payload)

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
        if self._token is not None:
            self._token.undeclare()
        self.session.close()
