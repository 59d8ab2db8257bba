"""The zero-install browser view (issue 15): ``services/webview.py`` and its page.

The server in-process: its event stream read with urllib (meta, the curve so far, the newest
states at a bounded rate, every point), a port in use, close() and a client that leaves. Then
the page in a real browser: headless Chromium, driven over the DevTools protocol, loads it while
a run feeds it; from two screenshots some trials apart the tests check that the cart-pole is
drawn where its state puts it (against ``core/plants/draw.py``'s own picture of that state) and
that the learning curve grew in between.

Chromium missing: the browser tests skip, except under CI=true, where they fail (CI installs
it). ``CHROMIUM=/path`` chooses another binary.
"""

from __future__ import annotations

import base64
import contextlib
import errno
import fcntl
import io
import json
import math
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.parse
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from irl.core.config import RunConfig
from irl.core.plants import draw
from irl.messages import CurvePoint, PlantState
from irl.services import webview
from irl.services.webview import WebView
from irl.tools.profiles import build_config

READ_TIMEOUT_S = 10.0  # any single read of the stream; far above what any step needs


def _config(profile: str = "cartpole-irawc", **overrides: Any) -> RunConfig:
    return build_config(profile, {"run_id": "web1", **overrides})


def _state(step: int, trial: int = 0, trial_step: int = 0, x: list[float] | None = None,
           run_id: str = "web1") -> PlantState:
    return PlantState(run_id=run_id, seq=step, plant_time=0.1 * step, wall_time=time.time(),
                      step=step, trial=trial, trial_step=trial_step,
                      x=x if x is not None else [0.0, 0.0, 0.0, 0.0],
                      reward=None if trial_step == 0 else 1.0)


def _point(trial: int, average: float | None = None) -> CurvePoint:
    # A rising, wobbling curve: any numbers do, the tests compare what was fed with what came.
    avg = math.tanh(trial / 10.0) if average is None else average
    return CurvePoint(trial=trial, steps=100 + trial, reward_per_step=avg + 0.1 * math.sin(trial),
                      average=avg, window=10, plant_time=10.0 * trial)


class _Stream:
    """The view's event stream as (event, data) pairs, read with urllib."""

    def __init__(self, url: str) -> None:
        self.resp = urllib.request.urlopen(url + "events", timeout=READ_TIMEOUT_S)
        assert self.resp.headers.get_content_type() == "text/event-stream"

    def next(self) -> tuple[str, Any] | None:
        """The next event, or None at the end of the stream (comments and retry skipped)."""
        event, data = None, []
        while True:
            line = self.resp.readline()
            if not line:
                return None
            line = line.decode().rstrip("\n")
            if not line:
                if event is not None:
                    return event, json.loads("\n".join(data))
                continue
            if line.startswith("event: "):
                event = line[len("event: "):]
            elif line.startswith("data: "):
                data.append(line[len("data: "):])

    def until(self, kind: str) -> Any:
        while (ev := self.next()) is not None:
            if ev[0] == kind:
                return ev[1]
        raise AssertionError(f"the stream ended before a {kind!r} event")

    def close(self) -> None:
        self.resp.close()


@pytest.fixture
def view():
    v = WebView(_config(), port=0)  # port 0: the kernel's choice, never in use
    yield v
    v.close()


# --- the server -------------------------------------------------------------------------------


def test_page_is_served_and_self_contained(view):
    with urllib.request.urlopen(view.url, timeout=READ_TIMEOUT_S) as r:
        assert r.headers.get_content_type() == "text/html"
        page = r.read().decode()
    assert page == (Path(webview.__file__).parent / "web" / "live.html").read_text()
    assert "EventSource" in page and "<canvas" in page
    # No CDN, no font, no request anywhere but the view's own server.
    assert "http://" not in page and "https://" not in page and "//cdn" not in page
    with pytest.raises(urllib.error.HTTPError) as e:
        urllib.request.urlopen(view.url + "nothing-here", timeout=READ_TIMEOUT_S)
    assert e.value.code == 404


def test_stream_starts_with_meta_and_the_whole_curve_then_states_and_points(view):
    cfg = _config()
    before = [_point(t) for t in (1, 2, 3)]
    for p in before:
        view.point(p)
    s = _Stream(view.url)
    try:
        kind, meta = s.next()
        assert kind == "meta"
        assert meta["run_id"] == cfg.run_id and meta["plant"] == cfg.plant.name
        assert meta["algorithm"] == cfg.algorithm.name
        assert meta["params"] == {"z_max": cfg.plant.params.z_max, "l": cfg.plant.params.l}
        assert meta["trials"] == cfg.stop.trials
        kind, curve = s.next()
        assert kind == "curve" and curve["points"] == [p.model_dump() for p in before]

        st = _state(7, trial=3, trial_step=2, x=[0.5, -0.1, 0.2, 0.3])
        view.state(st)
        assert s.until("state") == {"x": st.x, "trial": st.trial, "trial_step": st.trial_step,
                                    "step": st.step, "reward": st.reward,
                                    "plant_time": st.plant_time}
        view.point(_point(4))
        assert s.until("point") == _point(4).model_dump()
    finally:
        s.close()


@pytest.mark.parametrize("profile", ["lift-irawc", "mimo-irawc"])
def test_meta_of_the_other_plants_needs_no_parameters(profile):
    cfg = _config(profile)
    with WebView(cfg, port=0) as v:
        s = _Stream(v.url)
        kind, meta = s.next()
        s.close()
    assert kind == "meta" and meta["plant"] == cfg.plant.name and meta["params"] == {}


def test_states_are_rate_limited_newest_wins_and_no_point_is_dropped(view):
    """A lockstep-like flood: far more states than the stream sends, sent at most
    STATE_RATE_HZ a second; the last one sent is the last one fed; every point arrives."""
    feed_s = 1.5
    points_every = 200
    s = _Stream(view.url)
    s.until("curve")
    fed = {"states": 0, "points": 0, "call_s": 0.0}  # call_s: time inside view.state()

    def flood() -> None:
        t_end = time.monotonic() + feed_s
        step = 0
        while time.monotonic() < t_end:
            t0 = time.perf_counter()
            view.state(_state(step, trial=fed["points"], trial_step=step % points_every))
            fed["call_s"] += time.perf_counter() - t0
            step += 1
            if step % points_every == 0:
                fed["points"] += 1
                view.point(_point(fed["points"]))
        fed["states"] = step

    feeder = threading.Thread(target=flood)
    t0 = time.monotonic()
    feeder.start()
    states: list[tuple[float, dict]] = []
    points: list[dict] = []
    try:
        while True:
            kind, data = s.next()
            if kind == "state":
                states.append((time.monotonic(), data))
                # Stop once the feeder is done and its last state has come through.
                if not feeder.is_alive() and data["step"] == fed["states"] - 1:
                    break
            elif kind == "point":
                points.append(data)
    finally:
        feeder.join()
        s.close()
    elapsed = states[-1][0] - t0
    period = 1.0 / webview.STATE_RATE_HZ
    assert fed["states"] > 10 * len(states), "the flood was no flood: nothing to drop"
    # At most one state a period (one more for the first, sent at once).
    assert len(states) <= elapsed / period + 2
    # No bursts either: any ten in a row span at least half of ten periods. (Arrival times
    # carry the host's scheduling jitter, a period at times: single gaps prove nothing.)
    assert len(states) > 10
    t = np.array([t for t, _ in states])
    assert (t[10:] - t[:-10]).min() >= 0.5 * 10 * period, "a burst of states"
    steps = [d["step"] for _, d in states]
    assert steps == sorted(steps) and len(set(steps)) == len(steps)
    assert [p["trial"] for p in points] == list(range(1, fed["points"] + 1))
    # The run's side only stores: a call costs a tiny part of a period (the worst single one
    # is the host's scheduling, not the view's; see the stalled client's test for waiting).
    assert fed["call_s"] / fed["states"] < period / 100


def test_a_client_that_stops_reading_never_holds_up_the_run_or_close():
    """A client that asks for the stream and reads nothing: the server's writes to it block
    once the socket's buffers are full; the run's calls must not, nor close()."""
    v = WebView(_config(), port=0)
    url = urllib.parse.urlsplit(v.url)
    stalled = socket.create_connection((url.hostname, url.port))
    try:
        stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        stalled.sendall(b"GET /events HTTP/1.0\r\n\r\n")
        n = 0
        deadline = time.monotonic() + READ_TIMEOUT_S
        # Points are never dropped, so they fill the buffers: far more bytes than any socket
        # buffer holds (the autotuned maximum, /proc/sys/net/ipv4/tcp_wmem, a few MB).
        wmem = int(Path("/proc/sys/net/ipv4/tcp_wmem").read_text().split()[-1])
        size = len(webview._sse("point", _point(1).model_dump()))
        while n * size < 2 * wmem and time.monotonic() < deadline:
            n += 1
            v.point(_point(n))
            v.state(_state(n))
        assert n * size >= 2 * wmem, "feeding the view was held up"
    finally:
        t0 = time.monotonic()
        v.close()
        closed_in = time.monotonic() - t0
        stalled.close()
    assert closed_in < webview.CLOSE_JOIN_S, "close() waited for the stalled stream"
    assert not v._streams


def test_a_stream_with_nothing_to_send_waits_without_spinning(view):
    """Before the run's first state (a page opened early) and between states, a stream
    sleeps on the condition: the process's CPU with it connected is what it is without."""
    def cpu_share(seconds: float = 0.5) -> float:
        c0, t0 = time.process_time(), time.monotonic()
        time.sleep(seconds)
        return (time.process_time() - c0) / (time.monotonic() - t0)

    idle = cpu_share()
    s = _Stream(view.url)
    try:
        s.until("curve")
        waiting = cpu_share()
    finally:
        s.close()
    # A busy loop in the stream's thread takes a good part of a core even as it shares the
    # GIL with the sleeping test; a waiting stream takes nothing measurable.
    assert waiting < idle + 0.05, f"CPU {waiting:.0%} with an idle stream, {idle:.0%} without"


def test_a_port_in_use_is_one_line_naming_it():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(OSError) as e:
            WebView(_config(), port=port)
    msg = str(e.value)
    assert "\n" not in msg and str(port) in msg
    assert e.value.errno == errno.EADDRINUSE


def test_close_ends_a_connected_stream_and_the_server():
    v = WebView(_config(), port=0)
    url = v.url
    s = _Stream(url)
    s.until("curve")
    v.state(_state(1))
    s.until("state")
    t0 = time.monotonic()
    v.close()
    closed_in = time.monotonic() - t0
    while s.next() is not None:  # what was in flight, then the end (not a read timeout)
        pass
    s.close()
    assert closed_in < webview.CLOSE_JOIN_S, "close() waited for a stream to time out"
    with pytest.raises(urllib.error.URLError):
        urllib.request.urlopen(url, timeout=READ_TIMEOUT_S)
    v.close()  # twice is harmless


def test_a_client_that_leaves_ends_its_stream(view):
    s = _Stream(view.url)
    s.until("curve")
    deadline = time.monotonic() + READ_TIMEOUT_S
    while not view._streams and time.monotonic() < deadline:
        time.sleep(0.01)
    assert len(view._streams) == 1
    s.close()
    # The stream finds out on its next write: states keep coming, as in a run.
    step = 0
    while view._streams and time.monotonic() < deadline:
        view.state(_state(step))
        step += 1
        time.sleep(0.005)
    assert not view._streams, "the stream of a gone client kept running"
    s2 = _Stream(view.url)  # the server is still there for the next one
    assert s2.next()[0] == "meta"
    s2.close()


# --- the page in headless Chromium ------------------------------------------------------------


def _chromium() -> str:
    """The browser's path; skips the test without one (fails it under CI=true)."""
    names = [os.environ["CHROMIUM"]] if os.environ.get("CHROMIUM") else [
        "chromium", "chromium-browser", "google-chrome"]
    exe = next((found for n in names if (found := shutil.which(n))), None)
    if exe is None:
        why = f"headless Chromium is not installed ({' or '.join(names)} not found)"
        if os.environ.get("CI") == "true":
            pytest.fail(why + "; CI installs it (apt-get install chromium)")
        pytest.skip(why)
    return exe


# The flags: headless, no sandbox (containers, root), nothing the browser would fetch or
# sync on its own, one CSS pixel a screen pixel (the checks compare pixels with draw.py's),
# and the DevTools protocol over a pipe (fds 3 and 4): no port, no extra package.
CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--disable-quic",
    "--no-first-run", "--no-default-browser-check", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--disable-extensions", "--mute-audio",
    "--hide-scrollbars", "--force-device-scale-factor=1", "--remote-debugging-pipe",
]


class _Chromium:
    """Headless Chromium with one page, driven over the DevTools protocol on a pipe (messages
    are JSON, each ended by a NUL byte)."""

    def __init__(self, exe: str, profile: Path, size: tuple[int, int]) -> None:
        to_r, to_w = os.pipe()
        from_r, from_w = os.pipe()
        # The child's ends, above 4 first: dup2 to 3 and 4 must not overwrite one another.
        ends = [fcntl.fcntl(fd, fcntl.F_DUPFD_CLOEXEC, 10) for fd in (to_r, from_w)]
        os.close(to_r)
        os.close(from_w)

        def as_3_and_4() -> None:
            os.dup2(ends[0], 3)
            os.dup2(ends[1], 4)

        # close_fds=False: the stdlib closes fds after preexec_fn, 3 and 4 with them.
        self.proc = subprocess.Popen(
            [exe, *CHROMIUM_FLAGS, f"--window-size={size[0]},{size[1]}",
             f"--user-data-dir={profile}", "about:blank"],
            preexec_fn=as_3_and_4, close_fds=False, stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        for fd in ends:
            os.close(fd)
        self._w = os.fdopen(to_w, "wb", buffering=0)
        self._r = os.fdopen(from_r, "rb", buffering=0)
        self._id = 0
        self._replies: dict[int, dict] = {}
        self.requests: list[str] = []  # every URL the page asked for (Network.enable)
        self._cv = threading.Condition()
        threading.Thread(target=self._read, daemon=True).start()
        target = self.call("Target.createTarget", url="about:blank")["targetId"]
        self.session = self.call("Target.attachToTarget", targetId=target,
                                 flatten=True)["sessionId"]
        self.page("Page.enable")
        self.page("Emulation.setDeviceMetricsOverride", width=size[0], height=size[1],
                  deviceScaleFactor=1, mobile=False)

    def _read(self) -> None:
        buf = b""
        while chunk := self._r.read(1 << 16):
            buf += chunk
            *msgs, buf = buf.split(b"\0")
            for m in msgs:
                d = json.loads(m)
                if "id" in d:
                    with self._cv:
                        self._replies[d["id"]] = d
                        self._cv.notify_all()
                elif d.get("method") == "Network.requestWillBeSent":
                    self.requests.append(d["params"]["request"]["url"])

    def call(self, method: str, session: str | None = None, **params: Any) -> dict:
        self._id += 1
        i = self._id
        msg: dict[str, Any] = {"id": i, "method": method, "params": params}
        if session:
            msg["sessionId"] = session
        self._w.write(json.dumps(msg).encode() + b"\0")
        with self._cv:
            if not self._cv.wait_for(lambda: i in self._replies, READ_TIMEOUT_S):
                raise TimeoutError(f"Chromium did not answer {method}")
            d = self._replies.pop(i)
        if "error" in d:
            raise RuntimeError(f"{method}: {d['error']}")
        return d["result"]

    def page(self, method: str, **params: Any) -> dict:
        return self.call(method, session=self.session, **params)

    def js(self, expression: str) -> Any:
        r = self.page("Runtime.evaluate", expression=expression, awaitPromise=True,
                      returnByValue=True)
        if "exceptionDetails" in r:
            raise RuntimeError(f"{expression}: {r['exceptionDetails']}")
        return r["result"].get("value")

    def wait_js(self, expression: str, timeout: float) -> Any:
        deadline = time.monotonic() + timeout
        while not (v := self.js(expression)):
            if time.monotonic() > deadline:
                raise AssertionError(f"the page never had {expression}")
            time.sleep(0.05)
        return v

    def screenshot(self) -> np.ndarray:
        png = base64.b64decode(self.page("Page.captureScreenshot", format="png")["data"])
        return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))

    def close(self) -> None:
        with contextlib.suppress(OSError, TimeoutError, RuntimeError):
            self.call("Browser.close")
        try:
            self.proc.wait(READ_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def _rgb(css: str) -> tuple[int, int, int]:
    r, g, b = (int(v) for v in css[css.index("(") + 1:css.index(")")].split(","))
    return r, g, b


# An edge pixel blends a colour with its neighbour (anti-aliasing); within this of a colour on
# every channel is the colour. Well below the distance between any two of draw.py's colours.
COLOUR_TOL = 12


def _mask(img: np.ndarray, colour: tuple[int, int, int]) -> np.ndarray:
    return (np.abs(img.astype(int) - np.array(colour)) <= COLOUR_TOL).all(axis=-1)


def _centroid(mask: np.ndarray) -> np.ndarray:
    ys, xs = np.nonzero(mask)
    return np.array([xs.mean(), ys.mean()])


@dataclass
class _Shot:
    state: dict  # the state the plant picture shows
    drawn_points: int
    plant: np.ndarray  # the plant canvas's pixels
    curve: np.ndarray  # the curve canvas's pixels
    colours: dict[str, tuple[int, int, int]] = field(default_factory=dict)


BOX_JS = """(() => { const c = document.getElementById(%r), r = c.getBoundingClientRect();
  return [r.left + c.clientLeft, r.top + c.clientTop, c.clientWidth, c.clientHeight]; })()"""


def _shoot(b: _Chromium) -> _Shot:
    """One screenshot with the state it shows: the page holds its pictures meanwhile."""
    drawn = b.js("irlView.settle()")
    try:
        img = b.screenshot()
        boxes = {c: [round(v) for v in b.js(BOX_JS % c)] for c in ("plant", "curve")}
        colours = {k: _rgb(v) for k, v in b.js("irlView.colours").items()}
    finally:
        b.js("irlView.hold = false")

    def crop(box: list[int]) -> np.ndarray:
        x, y, w, h = box
        return img[y:y + h, x:x + w]

    return _Shot(drawn["state"], drawn["points"], crop(boxes["plant"]), crop(boxes["curve"]),
                 colours)


def _dilate(mask: np.ndarray, r: int) -> np.ndarray:
    """``mask`` grown by ``r`` pixels each way (a square neighbourhood)."""
    h, w = mask.shape
    padded = np.pad(mask, r)
    out = np.zeros_like(mask)
    for dy in range(2 * r + 1):
        for dx in range(2 * r + 1):
            out |= padded[dy:dy + h, dx:dx + w]
    return out


def _like_draw_py(plant: np.ndarray, ref: np.ndarray, colours: dict[str, tuple[int, int, int]],
                  names: tuple[str, ...], tol: float, apart: tuple[str, ...] = ()) -> None:
    """The page's picture and draw.py's of the same state, at the same size: each colour's
    pixels about as many, and where draw.py has them (centroids within ``tol`` pixels).

    Each colour is compared where neither picture has another colour of the plant on or
    beside it. A part drawn over another (the cart over a bound line it stands at) hides it
    differently in the two rasterisers by a pixel or so, and two bound lines far apart put
    their centroid in the middle: a line losing 3 % more of its pixels in one picture moved
    that centroid 5 px (a CI run, 2026-12-21; 6.5 px in another), so the colours ``apart``
    (the cart-pole's bounds) have each line placed on its own (``_sides``). What both pictures
    show is compared alike."""
    others = {n: c for n, c in colours.items() if n not in ("BG", "CURVE")}
    for name in names:
        hidden = np.zeros(plant.shape[:2], dtype=bool)
        for other, c in others.items():
            if other != name:
                hidden |= _mask(plant, c) | _mask(ref, c)
        hidden = _dilate(hidden, 2)  # the anti-aliased edge between two parts
        got = _mask(plant, colours[name]) & ~hidden
        want = _mask(ref, colours[name]) & ~hidden
        assert got.sum() > 0, f"no {name} pixels in the plant canvas"
        assert 0.5 < got.sum() / want.sum() < 2.0, f"{name}: {got.sum()} px, draw.py {want.sum()}"
        for side, (g, r) in _sides(name in apart, got, want).items():
            assert g.any() == r.any(), f"{name}{side}: {g.sum()} px, draw.py {r.sum()}"
            if not r.any():  # a line hidden whole in both
                continue
            off = np.abs(_centroid(g) - _centroid(r))
            assert (off <= tol).all(), f"{name}{side} drawn {off} px away from draw.py's"


def _sides(apart: bool, got: np.ndarray, want: np.ndarray) -> dict[str, tuple[np.ndarray, ...]]:
    """The parts of a colour to place one by one: with ``apart``, two lines each on its own
    (split midway between draw.py's), since their common centroid moves with how many pixels
    each keeps; else the colour whole."""
    if not apart:
        return {"": (got, want)}
    cols = np.arange(got.shape[1])
    mid = _centroid(want)[0]
    left, right = cols < mid, cols >= mid
    return {" (left)": (got & left, want & left), " (right)": (got & right, want & right)}


def _check_cartpole(shot: _Shot, z_max: float, l: float) -> None:  # noqa: E741
    """The page's cart-pole is draw.py's: its cart and pole where draw.py puts them."""
    for name in ("CART", "POLE", "BOUND"):
        assert shot.colours[name] == getattr(draw, name), f"{name} is not draw.py's colour"
    h, w = shot.plant.shape[:2]
    ref = draw.cartpole(shot.state["x"], z_max=z_max, l=l, size=(w, h))
    # Within about the pole's width: z moves the cart and the pole, omega turns the pole
    # about the pivot; a mirrored angle or a cart a few centimetres off is well outside.
    tol = max(3, int(0.05 * w / (2 * z_max + 1)))
    _like_draw_py(shot.plant, ref, shot.colours, ("CART", "POLE", "BOUND"), tol,
                  apart=("BOUND",))


def _curve_extent(shot: _Shot) -> tuple[int, int]:
    """(columns with a pixel of the curve's colour, the rightmost of them). The line runs
    unbroken from the first trial to the last: more trials, more columns (its pixel count
    need not grow, the value axis rescales under it)."""
    cols = np.nonzero(_mask(shot.curve, shot.colours["CURVE"]).any(axis=0))[0]
    return len(cols), int(cols.max()) if len(cols) else -1


def _browse(url: str, tmp: Path, trials_between: int, timeout: float, last_trial: int,
            save: Path | None = None) -> tuple[_Shot, _Shot, list[str]]:
    """Loads the page in headless Chromium, takes one screenshot once it shows the plant and
    some curve, and another ``trials_between`` trials later (by ``last_trial`` at the latest,
    the run's end); also every URL the page requested."""
    b = _Chromium(_chromium(), tmp / "chromium-profile", size=(700, 800))
    try:
        b.page("Network.enable")
        b.page("Page.navigate", url=url)
        b.wait_js("window.irlView && irlView.drawnState && irlView.drawnPoints >= 2", timeout)
        first = _shoot(b)
        later = min(first.drawn_points + trials_between, last_trial)
        b.wait_js(f"irlView.drawnPoints >= {later}", timeout)
        second = _shoot(b)
        if save is not None:
            # The picture for the docs: the page to its end, no empty space below.
            bottom = b.js("Math.ceil(document.querySelector('main').getBoundingClientRect()"
                          ".bottom)")
            b.page("Emulation.setDeviceMetricsOverride", width=700, height=int(bottom),
                   deviceScaleFactor=1, mobile=False)
            b.js("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
            Image.fromarray(b.screenshot()).save(save, optimize=True)
    finally:
        b.close()
    return first, second, b.requests


def _check_two_shots(first: _Shot, second: _Shot, z_max: float, l: float,  # noqa: E741
                     requests: list[str], url: str) -> None:
    # Self-contained: the page and its stream, nothing from anywhere else.
    assert requests and all(r.startswith(url) or r.startswith("data:") for r in requests), (
        requests)
    for shot in (first, second):
        _check_cartpole(shot, z_max, l)
    assert second.drawn_points > first.drawn_points
    n1, right1 = _curve_extent(first)
    n2, right2 = _curve_extent(second)
    assert n1 > 0, "no curve drawn"
    assert not np.array_equal(first.curve, second.curve), "the curve did not move"
    # More of the curve: the trial axis spans the run's trials, the curve grows to the right.
    assert right2 > right1 and n2 > n1


class _FakeRun(threading.Thread):
    """A lockstep-like cart-pole stream into a WebView: thousands of states a second (the pole
    swinging, the cart drifting) and a curve point every ``trial_len`` states."""

    def __init__(self, view: WebView, trial_len: int, max_trials: int) -> None:
        super().__init__(daemon=True)
        self.view, self.trial_len, self.max_trials = view, trial_len, max_trials
        self.stop = threading.Event()

    def run(self) -> None:
        step, trial = 0, 0
        while not self.stop.is_set() and trial < self.max_trials:
            ts = step % self.trial_len
            t = 0.1 * step
            x = [1.5 * math.sin(0.05 * t), 0.0, 0.8 * math.sin(0.7 * t), 0.0]
            self.view.state(_state(step, trial=trial, trial_step=ts, x=x))
            step += 1
            if step % self.trial_len == 0:
                trial += 1
                self.view.point(_point(trial))
            time.sleep(0.0002)  # about lockstep's rate; a bare loop would starve the server


def test_the_page_draws_a_fed_cartpole_and_its_growing_curve(tmp_path):
    """The page in headless Chromium, fed by a synthetic lockstep-like stream."""
    _chromium()
    cfg = _config(**{"stop.trials": 200})
    with WebView(cfg, port=0) as v:
        run = _FakeRun(v, trial_len=100, max_trials=cfg.stop.trials)
        run.start()
        try:
            first, second, requests = _browse(v.url, tmp_path, trials_between=5, timeout=20,
                                              last_trial=cfg.stop.trials)
        finally:
            run.stop.set()
            run.join()
    _check_two_shots(first, second, cfg.plant.params.z_max, cfg.plant.params.l, requests,
                     v.url)


IRL = [sys.executable, "-m", "irl.tools"]
RUN_TRIALS = 12  # as tests/test_live.py: the screenshots come 5 trials apart


def _wait_for_page(url: str, proc: subprocess.Popen, timeout: float) -> None:
    """Until the launch serves the page (it starts the view before the run's processes)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            with urllib.request.urlopen(url, timeout=READ_TIMEOUT_S):
                return
        except OSError:
            if proc.poll() is not None:
                raise AssertionError(f"the launch ended first: {proc.communicate()[1]}") from None
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def launch_with_page(tmp: Path, run_id: str, trials: int = RUN_TRIALS) -> tuple[
        subprocess.Popen, str]:
    """``irl launch --live --web-port`` of a lockstep cart-pole run, on free ports."""
    from tests.conftest import free_port_block

    base = free_port_block(7)  # the bus's five, then Foxglove's and the page's
    live_port, web_port = base + 5, base + 6
    p = subprocess.Popen([*IRL, "launch", "--profile", "cartpole-irawc", "--clock", "lockstep",
                          "--live", "--live-port", str(live_port), "--web-port", str(web_port),
                          "--base-port", str(base), "--trials", str(trials), "--until", "off",
                          "--quiet", "--run-id", run_id, "--recordings", str(tmp)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return p, f"http://127.0.0.1:{web_port}/"


@pytest.mark.slow
def test_the_page_draws_a_lockstep_run_live(tmp_path):
    """``irl launch --live --web-port``: headless Chromium on the page while the run runs,
    two screenshots some trials apart, then the run ends as it would have without."""
    _chromium()
    cfg = _config()  # the profile's cart-pole, as the launch builds it
    p, url = launch_with_page(tmp_path, "web-run")
    try:
        _wait_for_page(url, p, timeout=60)
        first, second, requests = _browse(url, tmp_path, trials_between=5, timeout=90,
                                          last_trial=RUN_TRIALS)
        _, err = p.communicate(timeout=180)
    finally:
        p.kill()
        p.wait()
    assert p.returncode == 0, err
    assert first.state["trial"] <= second.state["trial"] < RUN_TRIALS
    _check_two_shots(first, second, cfg.plant.params.z_max, cfg.plant.params.l, requests, url)
    assert (tmp_path / "web-run.mcap").exists()


@pytest.mark.parametrize(("profile", "x", "names"), [
    ("lift-irawc", [0.4, -0.7, 1.9, 0.0, 0.0, 0.0], ("CART", "LOAD")),
    ("mimo-irawc", [0.6, -1.3, 0.2, 1.1, -0.5], ("CART", "BOUND")),
])
def test_the_page_draws_the_lift_and_mimo_as_draw_py_does(tmp_path, profile, x, names):
    """One state, held: the page's picture of it against draw.py's (links and load; bars and
    references)."""
    exe = _chromium()
    cfg = _config(profile)
    with WebView(cfg, port=0) as v:
        v.point(_point(1))
        v.state(_state(3, trial=1, trial_step=3, x=x))
        b = _Chromium(exe, tmp_path / "chromium-profile", size=(700, 800))
        try:
            b.page("Page.navigate", url=v.url)
            b.wait_js("window.irlView && irlView.drawnState && irlView.drawnPoints >= 1", 20)
            shot = _shoot(b)
        finally:
            b.close()
    assert shot.state["x"] == x
    for name in names:
        assert shot.colours[name] == getattr(draw, name)
    h, w = shot.plant.shape[:2]
    ref = {"weightlifting": draw.lift, "mimo": draw.mimo}[cfg.plant.name](x, size=(w, h))
    _like_draw_py(shot.plant, ref, shot.colours, names, tol=3)
