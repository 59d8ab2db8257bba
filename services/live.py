"""The live view of a run (``irl launch --live``, ``irl replay publish --live``): a Foxglove
WebSocket server (the foxglove-sdk's) that streams every topic of the run as it travels, under
its model's JSON Schema, and the views' channels (``services/view.py``: the plant as a scene,
its plot-ready values, the learning curve); with a web port also the zero-install browser page
(``services/webview.py``).

``LiveView`` is fed (key, bytes, decoded message) by whoever has them: in a run the recorder,
which receives, decodes and derives the views of every message anyway (``live`` in the run's
config), and the replay tool from the file. The server is Rust underneath: ``log`` copies the
bytes into each subscribed client's queue (1 024 messages, the oldest dropped for a slow
client) and returns, so a viewer never holds up a run.

Listens on loopback by default: the run's messages carry its config and weights, and Foxglove's
protocol has no authentication. ``--live-host 0.0.0.0`` is the user's explicit choice.

Why the recorder: a first version subscribed the launcher to every topic and fed the view from
there. One more subscriber of the states and actions, decoding them in one more process at the
instant the explorer must answer, added 1.2-2 ms to the median state -> action latency under the
default (nice) scheduling, watched or not (docs/benchmarks.md, "The live view"). Every thread of
the view (the Foxglove server's own, the page's) runs at ``VIEW_NICE``, below the recorder.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import threading

import foxglove
from pydantic import BaseModel

from irl.core.config import RunConfig
from irl.messages import TOPICS, CurvePoint, PlantState, key
from irl.services.view import CURVE_TOPIC, VIEW_CHANNELS, RunView

DEFAULT_PORT = 8765  # Foxglove's own default for a WebSocket connection
VIEW_NICE = 10  # the view's threads: below the recorder (-5 in realtime) and control (-10)


def lower_this_thread() -> None:
    """This thread at ``VIEW_NICE`` (on Linux nice is per thread, and a thread inherits its
    creator's: the threads the view starts from here are low too)."""
    with contextlib.suppress(OSError, AttributeError):
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), VIEW_NICE)


def start_low(make):
    """``make()`` called in a thread of its own at ``VIEW_NICE``, so that every thread it starts
    (the Foxglove server's runtime, the page's server) is low as well; its result, or its
    exception raised here."""
    out: list = []

    def call() -> None:
        lower_this_thread()
        try:
            out.append(make())
        except BaseException as e:  # handed to the caller below
            out.append(e)

    t = threading.Thread(target=call, name="live-view-start")
    t.start()
    t.join()
    if isinstance(out[0], BaseException):
        raise out[0]
    return out[0]


class LiveViewError(RuntimeError):
    """The live view cannot serve (a port in use): one line, before any process starts."""


def check_ports(host: str, port: int, web_port: int | None) -> None:
    """The view's ports are free on ``host``, or a one-line LiveViewError naming the flag:
    checked by the launcher before any process starts (the recorder, which serves the view,
    would otherwise fail alone, its reason in the run's log)."""
    for p, flag in ((port, "--live-port"), (web_port, "--web-port")):
        if p is None or p == 0:
            continue
        with socket.socket() as s:
            try:
                s.bind((host, p))
            except OSError as e:
                raise LiveViewError(f"live view: cannot listen on {host}:{p} ({flag}): "
                                    f"{e.strerror or e}") from None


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

    def feed(self, key_expr: str, payload: bytes, msg: BaseModel, log_ns: int,
             views: list[tuple[str, bytes]] | None = None) -> None:
        """One message of the run: on its channel as it travelled, then what the views make
        of it: ``views`` if the caller derived them already (the recorder), else our own."""
        ch = self.channels.get(key_expr)
        if ch is None:
            return
        ch.log(payload, log_time=log_ns)
        if views is None:
            try:
                views = self.view.feed(msg, log_ns)
            except (IndexError, TypeError, ValueError):  # a wrong-shape state: not drawn
                views = []
        for topic, data in views:
            self.channels[topic].log(data, log_time=log_ns)
            if self.web is not None and topic == CURVE_TOPIC:
                self.web.point(CurvePoint.model_validate_json(data))
        if self.web is not None and isinstance(msg, PlantState):
            self.web.state(msg)

    def close(self) -> None:
        if self.web is not None:
            self.web.close()
        self.server.stop()
