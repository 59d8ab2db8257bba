"""The live view of a run (``irl launch --live``, ``irl replay publish --live``): a Foxglove
WebSocket server (the foxglove-sdk's) that streams every topic of the run as it travels, under
its model's JSON Schema, and the views' channels (``services/view.py``: the plant as a scene,
its plot-ready values, the learning curve); with a web port also the zero-install browser page
(``services/webview.py``).

``LiveView`` is fed (key, bytes, decoded message) by whoever has them: the launcher's thread
below from the bus, the replay tool from the file. The server is Rust underneath: ``log``
copies the bytes into each subscribed client's queue (1 024 messages, the oldest dropped for a
slow client) and returns, so a viewer never holds up a run. The scene is built only while a
client is subscribed to it.

Listens on loopback by default: the run's messages carry its config and weights, and Foxglove's
protocol has no authentication. ``--live-host 0.0.0.0`` is the user's explicit choice.
"""

from __future__ import annotations

import json
import logging
import threading
import time

import foxglove
from pydantic import BaseModel

from irl.core.config import RunConfig
from irl.messages import TOPICS, CurvePoint, PlantState, key, topic_of
from irl.services.bus import Bus
from irl.services.view import CURVE_TOPIC, VIEW_CHANNELS, RunView

log = logging.getLogger(__name__)

DEFAULT_PORT = 8765  # Foxglove's own default for a WebSocket connection


class LiveViewError(RuntimeError):
    """The live view cannot serve (a port in use): one line, before any process starts."""


class LiveView:
    """A Foxglove server with one channel per topic of ``cfg``'s run and per view channel,
    and optionally the browser page on ``web_port``."""

    def __init__(self, cfg: RunConfig, host: str = "127.0.0.1", port: int = DEFAULT_PORT,
                 web_port: int | None = None) -> None:
        self.ctx = foxglove.Context()
        try:
            self.server = foxglove.start_server(name=f"irl {cfg.run_id}", host=host, port=port,
                                                context=self.ctx)
        except Exception as e:  # the SDK raises its own error type; one line with the port
            raise LiveViewError(f"live view: cannot listen on {host}:{port} (--live-port): "
                                f"{e}") from None
        self.host, self.port = host, self.server.port
        self.channels: dict[str, foxglove.Channel] = {}
        for suffix, topic in TOPICS.items():
            k = key(cfg.run_id, suffix)
            schema = foxglove.Schema(name=f"irl.{topic.model.__name__}", encoding="jsonschema",
                                     data=json.dumps(topic.model.model_json_schema()).encode())
            self.channels[k] = foxglove.Channel(k, schema=schema, message_encoding="json",
                                                context=self.ctx)
        for vc in VIEW_CHANNELS:
            schema = foxglove.Schema(name=vc.schema_name, encoding=vc.schema_encoding,
                                     data=vc.schema_data)
            self.channels[vc.topic] = foxglove.Channel(vc.topic, schema=schema,
                                                       message_encoding=vc.message_encoding,
                                                       context=self.ctx)
        self.view = RunView(cfg)
        self.web = None
        if web_port is not None:
            from irl.services.webview import WebView

            try:
                self.web = WebView(cfg, host, web_port)
            except OSError as e:
                self.server.stop()
                raise LiveViewError(f"{e} (--web-port)") from None

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def feed(self, key_expr: str, payload: bytes, msg: BaseModel, log_ns: int) -> None:
        """One message of the run: on its channel as it travelled, then what the views make
        of it (each view channel only if someone watches it; the curve always, it is cheap
        and the page keeps its history)."""
        ch = self.channels.get(key_expr)
        if ch is None:
            return
        ch.log(payload, log_time=log_ns)
        watched = any(self.channels[vc.topic].has_sinks() for vc in VIEW_CHANNELS)
        if not (watched or self.web is not None):
            self.view.feed(msg, log_ns)  # keeps the curve and the last action current
            return
        for topic, data in self.view.feed(msg, log_ns):
            self.channels[topic].log(data, log_time=log_ns)
            if self.web is not None and topic == CURVE_TOPIC:
                self.web.point(CurvePoint.model_validate_json(data))
        if self.web is not None and isinstance(msg, PlantState):
            self.web.state(msg)

    def close(self) -> None:
        if self.web is not None:
            self.web.close()
        self.server.stop()


class BusFeed:
    """A thread that feeds a LiveView from the run's bus (every topic), decoding and
    validating as every subscriber does; the Zenoh callback only enqueues."""

    def __init__(self, cfg: RunConfig, bus: Bus, live: LiveView) -> None:
        self.cfg, self.live = cfg, live
        self.inbox = bus.subscribe("**")
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="live-view", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            item = self.inbox.get_raw(timeout=0.1)
            if item is None:
                continue
            k, payload = item
            t = topic_of(k)
            msg = self.inbox.decode(payload, t.model, self.cfg.run_id) if t else None
            if msg is not None:
                try:
                    self.live.feed(k, payload, msg, time.time_ns())
                except Exception:  # a view's failure must not end the run it watches
                    log.exception("live view: could not show a message on %s", k)

    def close(self) -> None:
        self._stop.set()
        self.thread.join(timeout=2)
