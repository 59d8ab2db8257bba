"""The live view (services/live.py) through a Foxglove WebSocket client during a lockstep
``irl launch --live``, the view channels the recorder writes, and ``irl replay scene``.

The client speaks the Foxglove WebSocket protocol (subprotocol ``foxglove.sdk.v1``): the server's
``advertise`` lists each channel with its schema; a ``subscribe`` brings binary frames
``0x01 | subscription id u32 | log time u64 | payload``. Every payload received is validated
against the schema its channel advertised: JSON Schema for the bus's topics and the curve, the
protobuf FileDescriptorSet for the scene."""

from __future__ import annotations

import asyncio
import base64
import json
import math
import socket
import struct
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import jsonschema
import pytest
import websockets

from irl.core.plants.scene import CART_H
from irl.messages import TOPICS, PlantState, key
from irl.services import recordings
from irl.services.view import CURVE_TOPIC, SCENE_TOPIC, SERIES_TOPIC
from tests.conftest import free_port_block
from tests.test_scene import decoder

IRL = [sys.executable, "-m", "irl.tools"]
TRIALS = 40  # long enough (a few seconds of lockstep) for the client to join while it runs


def launch(tmp: Path, run_id: str, *extra: str) -> subprocess.Popen:
    base = free_port_block(5)
    p = subprocess.Popen([*IRL, "launch", "--profile", "cartpole-irawc", "--trials", str(TRIALS),
                          "--until", "off", "--quiet", "--base-port", str(base), "--run-id",
                          run_id, "--recordings", str(tmp), *extra],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return p


async def watch(port: int, run_id: str, want: set[str], n: int, timeout: float = 90.0):
    """Connect (retrying while the launch starts), subscribe to ``want``, and return the
    advertised channels and the (log time, payload) frames per topic, at least ``n`` of the
    scene and state each (or what came by the end of the run)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            ws = await websockets.connect(f"ws://127.0.0.1:{port}",
                                          subprotocols=["foxglove.sdk.v1"])
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.2)
    frames: dict[str, list[tuple[int, bytes]]] = defaultdict(list)
    async with ws:
        channels: dict[str, dict] = {}
        while not want <= channels.keys():
            m = await asyncio.wait_for(ws.recv(), 10)
            if isinstance(m, str) and (d := json.loads(m))["op"] == "advertise":
                channels.update({c["topic"]: c for c in d["channels"]})
        subs = {i: t for i, t in enumerate(sorted(want))}
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": i, "channelId": channels[t]["id"]} for i, t in subs.items()]}))
        state = key(run_id, "plant/state")
        while min(len(frames[SCENE_TOPIC]), len(frames[state])) < n:
            # The plant steps once every process is up: under load that takes a while after
            # the view (the recorder's) is up; once stepping, messages come every millisecond.
            got = sum(map(len, frames.values()))
            wait = 10 if got else max(10.0, deadline - time.monotonic())
            try:
                m = await asyncio.wait_for(ws.recv(), wait)
            except (TimeoutError, websockets.ConnectionClosed):
                break
            if isinstance(m, bytes) and m[0] == 0x01:
                sid, log_time = struct.unpack_from("<IQ", m, 1)
                frames[subs[sid]].append((log_time, m[13:]))
    return channels, frames


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    """A lockstep run with the live view, watched by a Foxglove client while it runs."""
    tmp = tmp_path_factory.mktemp("live")
    run_id = "live-fox"
    port = free_port_block(1)
    p = launch(tmp, run_id, "--live", "--live-port", str(port))
    want = {SCENE_TOPIC, CURVE_TOPIC, SERIES_TOPIC, key(run_id, "plant/state")}
    try:
        channels, frames = asyncio.run(watch(port, run_id, want, n=150))
        _, err = p.communicate(timeout=120)
    finally:
        p.kill()
    assert p.returncode == 0, err
    return tmp / f"{run_id}.mcap", run_id, channels, frames


@pytest.mark.slow
def test_a_foxglove_client_gets_the_run_under_the_schemas_advertised(live_run):
    _, run_id, channels, frames = live_run
    # every topic of the run and every view channel is advertised, each under its schema
    assert {key(run_id, s) for s in TOPICS} | {SCENE_TOPIC, SERIES_TOPIC, CURVE_TOPIC} \
        <= channels.keys()
    state_topic = key(run_id, "plant/state")
    for topic in (state_topic, SERIES_TOPIC, CURVE_TOPIC):
        ch = channels[topic]
        assert (ch["encoding"], ch["schemaEncoding"]) == ("json", "jsonschema")
        schema = json.loads(ch["schema"])
        for _, payload in frames[topic]:
            jsonschema.validate(json.loads(payload), schema)
    sc = channels[SCENE_TOPIC]
    assert (sc["encoding"], sc["schemaName"]) == ("protobuf", "foxglove.SceneUpdate")
    SceneUpdate = decoder(base64.b64decode(sc["schema"]), sc["schemaName"])
    scenes = {t: SceneUpdate.FromString(b) for t, b in frames[SCENE_TOPIC]}
    states = {t: PlantState.model_validate_json(b) for t, b in frames[state_topic]}
    assert len(scenes) >= 150 and len(states) >= 150, {t: len(f) for t, f in frames.items()}
    assert len(frames[CURVE_TOPIC]) >= 1
    # A state and the scene drawn from it share their log time: the pole is where x puts it.
    paired = scenes.keys() & states.keys()
    assert len(paired) >= 100
    for t in paired:
        x = states[t].x
        pole = scenes[t].entities[0].lines[1]
        assert pole.points[0].x == pytest.approx(x[0])
        assert pole.points[0].z == pytest.approx(CART_H)
        assert pole.points[1].x - pole.points[0].x == pytest.approx(math.sin(x[2]))  # 2 l = 1 m


@pytest.mark.slow
def test_the_recording_holds_the_view_channels(live_run):
    path, run_id, _, _ = live_run
    rec = recordings.load(path)
    states = rec.counts[key(run_id, "plant/state")]
    assert rec.channels[SCENE_TOPIC] == "foxglove.SceneUpdate"
    assert rec.counts[SCENE_TOPIC] == rec.counts[SERIES_TOPIC] == states > 0
    assert rec.counts[CURVE_TOPIC] == len(rec.trials) == TRIALS


def series_of(path: Path) -> list[bytes]:
    with open(path, "rb") as f:
        return [m.data for _s, c, m in recordings.raw_messages(f) if c.topic == SERIES_TOPIC]


def without_views(src: Path, dst: Path) -> None:
    """A copy of ``src`` with only the bus's channels: a recording as made before the views
    (or with record.view off)."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(src, "rb") as f, open(dst, "wb") as g:
        r = make_reader(f)
        w = Writer(g)
        w.start()
        ids: dict[int, int] = {}
        for meta in r.iter_metadata():
            w.add_metadata(meta.name, dict(meta.metadata))
        for schema, ch, m in r.iter_messages(log_time_order=False):
            if not ch.topic.startswith("irl/"):
                continue
            if ch.id not in ids:
                sid = w.register_schema(schema.name, schema.encoding, schema.data)
                ids[ch.id] = w.register_channel(ch.topic, ch.message_encoding, sid)
            w.add_message(ids[ch.id], log_time=m.log_time, data=m.data,
                          publish_time=m.publish_time, sequence=m.sequence)
        w.finish()


@pytest.mark.slow
def test_replay_scene_gives_an_older_recording_the_views_the_recorder_writes(live_run, tmp_path):
    path, run_id, _, _ = live_run
    old = tmp_path / f"{run_id}.mcap"
    without_views(path, old)
    assert SCENE_TOPIC not in recordings.load(old).channels
    r = subprocess.run([*IRL, "replay", "scene", str(old)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    new = old.with_name(f"{run_id}.scene.mcap")
    assert r.stdout.strip().startswith(f"wrote {new}")
    rec = recordings.load(new)
    assert rec.counts[SCENE_TOPIC] == rec.counts[key(run_id, "plant/state")]
    assert rec.counts[CURVE_TOPIC] == len(rec.trials) == TRIALS
    # derived from the same messages in the file's order: the series the recorder wrote
    assert series_of(new) == series_of(path)
    again = subprocess.run([*IRL, "replay", "scene", str(new), "-o", str(tmp_path / "x.mcap")],
                           capture_output=True, text=True)
    assert again.returncode == 2
    assert again.stderr.strip() == f"irl: error: {new} has the view channels already"


@pytest.mark.parametrize("flag", ["--live-port", "--web-port"])
def test_a_view_port_in_use_is_one_line_naming_it_and_nothing_is_started(tmp_path, flag):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        base = free_port_block(6)  # the bus's five, then the other view port
        other = "--web-port" if flag == "--live-port" else "--live-port"
        r = subprocess.run([*IRL, "launch", "--live", flag, str(port), other, str(base + 5),
                            "--base-port", str(base), "--recordings", str(tmp_path),
                            "--trials", "1"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1
    assert r.stderr.strip() == (f"irl: error: live view: cannot listen on 127.0.0.1:{port} "
                                f"({flag}): Address already in use")
    assert not list(tmp_path.glob("*.mcap"))  # no recorder was started
