"""The zero-install browser view of a run: a small HTTP server on loopback serving one page
(``web/live.html``) and a Server-Sent Events stream the page draws from: the plant as
``core/plants/draw.py`` draws it and the learning curve, live, for a user without Foxglove.

``GET /`` is the page; ``GET /events`` is ``text/event-stream`` of JSON events:

* ``meta`` once on connect: run id, plant, algorithm, clock, the trial limit (or null) and the
  plant parameters the drawing needs (the cart-pole's ``z_max`` and ``l``);
* ``curve`` once on connect: every point of the learning curve so far (a page opened late, or
  reconnected, starts with the whole curve);
* ``state``: the newest plant state, at most ``STATE_RATE_HZ`` a second per stream; states that
  arrive faster are dropped, the newest wins (a lockstep run makes thousands a second, and a
  page shown 25 times a second has no use for the rest);
* ``point``: one per finished trial, none dropped.

The run's side (``state``, ``point``) only stores under a lock and wakes the streams: it never
waits for a client, whatever the clients do. Each stream is served by its own (daemon) handler
thread of a stdlib ``ThreadingHTTPServer``: no new dependency.
"""

from __future__ import annotations

import contextlib
import json
import socket
import threading
import time
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any

from irl.core.config import RunConfig
from irl.messages import CurvePoint, PlantState

STATE_RATE_HZ = 25.0  # state events per second and stream, at most
KEEPALIVE_S = 10.0  # an idle stream sends a comment this often: a gone client shows on write
RETRY_MS = 1000  # the page's EventSource reconnects after this when the stream drops
CLOSE_GRACE_S = 0.25  # close() lets the streams end by themselves this long, then cuts them
CLOSE_JOIN_S = 2.0  # close() waits this long, at most, for the streams to end
WRITE_TIMEOUT_S = 30.0  # a client that reads nothing for this long is dropped


def _page() -> bytes:
    return resources.files("irl.services").joinpath("web/live.html").read_bytes()


def _meta(cfg: RunConfig) -> dict[str, Any]:
    """What the page needs to know of the run before its first state: the plant's name picks
    the drawing, and the cart-pole's drawing is scaled by its track and pole."""
    params: dict[str, float] = {}
    if cfg.plant.name == "cartpole":
        params = {"z_max": float(cfg.plant.params.z_max), "l": float(cfg.plant.params.l)}
    # The trial limit, when there is one, fixes the curve's trial axis: the curve grows
    # across it rather than the axis shrinking under it.
    return {"run_id": cfg.run_id, "plant": cfg.plant.name, "algorithm": cfg.algorithm.name,
            "clock": cfg.clock, "trials": cfg.stop.trials, "params": params}


def _state_event(msg: PlantState) -> dict[str, Any]:
    return {"x": list(msg.x), "trial": msg.trial, "trial_step": msg.trial_step, "step": msg.step,
            "reward": msg.reward, "plant_time": msg.plant_time}


def _sse(event: str, data: Any) -> bytes:
    # One line of JSON: SSE ends a message at an empty line, and json.dumps never writes one.
    return f"event: {event}\ndata: {json.dumps(data, separators=(',', ':'))}\n\n".encode()


class _Server(ThreadingHTTPServer):
    daemon_threads = True  # a stream left open by a client never keeps the process alive
    view: WebView


class _Handler(BaseHTTPRequestHandler):
    server: _Server
    server_version = "irl-webview"
    # Applied to the connection (StreamRequestHandler.setup): a stalled client's write times
    # out, and its thread ends, instead of holding on for ever.
    timeout = WRITE_TIMEOUT_S

    def log_message(self, format: str, *args: Any) -> None:
        pass  # the run's console is the launcher's: no line per request

    def do_GET(self) -> None:
        path = self.path.split("?", 1)[0]
        try:
            if path in ("/", "/index.html"):
                self._send_page()
            elif path == "/events":
                self.server.view._stream(self)
            else:
                self.send_error(HTTPStatus.NOT_FOUND)
        except (BrokenPipeError, ConnectionResetError, ConnectionAbortedError, TimeoutError):
            pass  # the client left, or stopped reading: nothing to tell anyone

    def _send_page(self) -> None:
        body = _page()
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", "text/html; charset=utf-8")
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)


class WebView:
    """The browser view's server: binds ``host:port`` and serves from a daemon thread at once.

    ``state`` and ``point`` are the run's side, called from any thread, as often as the run
    makes states: O(1), never blocking on a client. ``close`` ends every stream and the server.
    """

    def __init__(self, cfg: RunConfig, host: str = "127.0.0.1", port: int = 8080) -> None:
        self._meta = _meta(cfg)
        self._cond = threading.Condition()
        self._state: PlantState | None = None
        self._state_seq = 0  # counts state() calls: a stream sends when it moved on
        self._points: list[dict[str, Any]] = []
        self._closed = False
        self._streams: dict[threading.Thread, socket.socket] = {}  # each with its client
        try:
            self._server = _Server((host, port), _Handler)
        except OSError as e:
            # One line the launcher can print as it is; errno kept for callers that test it.
            err = OSError(f"web view: cannot listen on {host}:{port}: {e.strerror or e}")
            err.errno = e.errno
            raise err from None
        self._server.view = self
        self._host = host
        self._port = int(self._server.server_address[1])  # port 0: the one the kernel gave
        self._thread = threading.Thread(target=self._server.serve_forever,
                                        kwargs={"poll_interval": 0.2}, name="webview",
                                        daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"http://{self._host}:{self._port}/"

    def state(self, msg: PlantState) -> None:
        """The plant's newest state; the one before, if no stream took it yet, is dropped."""
        with self._cond:
            self._state = msg
            self._state_seq += 1
            self._cond.notify_all()

    def point(self, p: CurvePoint) -> None:
        """A finished trial's point on the learning curve; every stream sends every point."""
        d = p.model_dump()
        with self._cond:
            self._points.append(d)
            self._cond.notify_all()

    def close(self) -> None:
        """Ends every stream (each sends what it has and returns), then the server. A stream
        stuck writing to a client that stopped reading has its socket shut under it."""
        with self._cond:
            if self._closed:
                return
            self._closed = True
            self._cond.notify_all()
            streams = dict(self._streams)
        self._server.shutdown()
        self._server.server_close()
        deadline = time.monotonic() + CLOSE_JOIN_S
        grace = time.monotonic() + CLOSE_GRACE_S
        for t in streams:
            t.join(max(0.0, grace - time.monotonic()))
        for t, sock in streams.items():
            if t.is_alive():
                with contextlib.suppress(OSError):
                    sock.shutdown(socket.SHUT_RDWR)
        for t in streams:
            t.join(max(0.0, deadline - time.monotonic()))

    def __enter__(self) -> WebView:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- one stream, in its handler's thread -------------------------------------------------

    def _stream(self, h: _Handler) -> None:
        me = threading.current_thread()
        with self._cond:
            if self._closed:
                h.send_error(HTTPStatus.SERVICE_UNAVAILABLE)
                return
            self._streams[me] = h.connection
            points = list(self._points)
        try:
            h.send_response(HTTPStatus.OK)
            h.send_header("Content-Type", "text/event-stream")
            h.send_header("Cache-Control", "no-store")
            h.end_headers()
            w = h.wfile
            w.write(f"retry: {RETRY_MS}\n\n".encode())
            w.write(_sse("meta", self._meta))
            w.write(_sse("curve", {"points": points}))
            w.flush()
            self._pump(w, len(points))
        finally:
            with self._cond:
                self._streams.pop(me, None)

    def _pump(self, w: Any, n_points: int) -> None:
        """Sends what is new until close(): every new point, and the newest state when the
        last one sent is 1/STATE_RATE_HZ old. Disconnects surface as write errors."""
        period = 1.0 / STATE_RATE_HZ
        sent_seq = 0  # the _state_seq of the last state sent; 0: none (nor any to send)
        last_state = float("-inf")  # monotonic time of the last state event
        last_write = time.monotonic()
        while True:
            with self._cond:
                while (not self._closed and self._state_seq == sent_seq
                       and len(self._points) == n_points):
                    if not self._cond.wait(KEEPALIVE_S):
                        break
                closed = self._closed
                new_points = self._points[n_points:]
                due = time.monotonic() - last_state >= period
                state = self._state if (self._state_seq != sent_seq and due) else None
                if state is not None:
                    sent_seq = self._state_seq
            out = b"".join(_sse("point", p) for p in new_points)
            n_points += len(new_points)
            if state is not None:
                out += _sse("state", _state_event(state))
                last_state = time.monotonic()
            now = time.monotonic()
            if not out and now - last_write >= KEEPALIVE_S:
                out = b": keepalive\n\n"
            if out:
                w.write(out)
                w.flush()
                last_write = now
            if closed:
                return
            if state is None and not new_points:
                # A state arrived too soon after the last one sent: sleep out the period
                # rather than wait on the condition, which the run notifies thousands of
                # times a second. Points wait at most one period.
                time.sleep(max(0.0, last_state + period - time.monotonic()))
