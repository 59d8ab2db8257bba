"""``irl replay``: a recording's summary, its recovery, the views added to an older one, and
its messages back on the bus (optionally served live to Foxglove and the browser page).

Reading goes through ``irl.services.recordings`` (one reader for the tools and the learner);
``irl replay plot`` draws with ``irl.tools.plots``.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from irl.core.config import RunConfig
from irl.core.metrics import step_weighted_curve, trials_to_threshold
from irl.messages import topic_of
from irl.services.bus import Bus
from irl.services.recordings import (
    Recording,
    RecordingError,
    check_header,
    check_recording,
    raw_run_messages,
)
from irl.tools.thesis import threshold


def summary_text(rec: Recording) -> str:
    lines = [f"recording {rec.path}"]
    if len(rec.segments) > 1:  # a restarted recorder went on in a file of its own
        lines.append(f"  and {len(rec.segments) - 1} later segment(s), read as one: "
                     + ", ".join(p.name for p in rec.segments[1:]))
    cfg = rec.config
    if cfg:
        a = cfg.get("algorithm", {})
        lines.append(
            f"run {cfg.get('run_id')}  seed {cfg.get('seed')}  clock {cfg.get('clock')}  "
            f"plant {cfg.get('plant', {}).get('name')}  algorithm {a.get('name')}"
        )
        lines.append("config " + json.dumps(cfg, sort_keys=True))
        lines.append("seeds  " + json.dumps(rec.seeds, sort_keys=True))
    lines.append("channels:")
    for topic, schema in sorted(rec.channels.items()):
        lines.append(f"  {topic:<40} {schema:<22} {rec.counts.get(topic, 0):>9} messages")
    lines.append(f"trials: {len(rec.trials)}")
    lines.append(f"  {'trial':>5} {'steps':>6} {'total':>9} {'mean':>7}  end")
    for t in rec.trials:
        mean = t.total_reward / max(t.steps, 1)
        lines.append(f"  {t.trial:>5} {t.steps:>6} {t.total_reward:>9.2f} {mean:>7.3f}  {t.reason}")
    if len(rec.trials) >= 10:
        curve = step_weighted_curve(rec.rewards, rec.steps)
        plant = cfg.get("plant", {}).get("name", "")
        thr = threshold(plant)
        line = f"step-weighted average of the last 10 trials: {curve[-1]:.3f}"
        if thr is not None:
            hit = trials_to_threshold(rec.rewards, rec.steps, thr)
            line += f"; reached {thr} after {hit} trials" if hit else f"; {thr} not reached"
        lines.append(line)
    return "\n".join(lines)


# -- recover: a finished copy of what reached the disk ---------------------------------------


@dataclass
class Recovered:
    out: Path
    messages: int
    schemas: int
    channels: int
    metadata: int
    attachments: int
    complete: bool  # the source had its footer (it was finished already)


def recover(path: str | Path, out: str | Path | None = None) -> Recovered:
    """Copy every intact record of a (maybe unfinished) MCAP file into a finished one:
    header, schemas, channels, metadata, attachments and messages, in file order. Reading
    stops at the first damaged record (a crash's torn tail)."""
    from mcap.records import Attachment, Channel, Footer, Header, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader
    from mcap.writer import CompressionType, Writer

    path = check_header(path)  # missing, empty or not MCAP: one line, and no output file
    out = Path(out) if out else path.with_name(path.name.removesuffix(".mcap") + ".recovered.mcap")
    if out.resolve() == path.resolve():
        raise RecordingError("recover: the output must differ from the input")
    schemas: dict[int, int] = {}
    channels: dict[int, int] = {}
    pending: dict[int, Channel] = {}  # channels whose schema has not appeared (yet)
    topics: list[str] = []
    n = {"messages": 0, "metadata": 0, "attachments": 0}
    complete = False
    with open(path, "rb") as f, open(out, "wb") as g:
        w: Writer | None = None

        def writer(profile: str = "", library: str = "intensive-rl (recovered)") -> Writer:
            nonlocal w
            if w is None:
                w = Writer(g, compression=CompressionType.ZSTD)
                w.start(profile=profile, library=library)
            return w

        def add_channel(c: Channel) -> None:
            topics.append(c.topic)
            sid = schemas.get(c.schema_id, 0) if c.schema_id else 0
            channels[c.id] = writer().register_channel(
                topic=c.topic, message_encoding=c.message_encoding, schema_id=sid,
                metadata=dict(c.metadata))

        try:
            for r in StreamReader(f, record_size_limit=1 << 30).records:
                if isinstance(r, Header):
                    writer(r.profile, r.library)
                elif isinstance(r, Schema):
                    if r.id not in schemas:
                        schemas[r.id] = writer().register_schema(r.name, r.encoding, r.data)
                        for cid, c in list(pending.items()):
                            if c.schema_id == r.id:
                                add_channel(pending.pop(cid))
                elif isinstance(r, Channel):
                    if r.id not in channels:
                        if r.schema_id and r.schema_id not in schemas:
                            pending[r.id] = r
                        else:
                            add_channel(r)
                elif isinstance(r, Message):
                    if r.channel_id in channels:
                        writer().add_message(channels[r.channel_id], log_time=r.log_time,
                                             data=r.data, publish_time=r.publish_time,
                                             sequence=r.sequence)
                        n["messages"] += 1
                elif isinstance(r, Metadata):
                    writer().add_metadata(r.name, dict(r.metadata))
                    n["metadata"] += 1
                elif isinstance(r, Attachment):
                    writer().add_attachment(r.create_time, r.log_time, r.name, r.media_type,
                                            r.data)
                    n["attachments"] += 1
                elif isinstance(r, Footer):
                    complete = True
                    break
        except Exception:  # the torn tail of an unfinished file: everything before it is kept
            pass
        why = ("not an MCAP file (no intact header)" if w is None
               else None if any(topic_of(t) for t in topics)
               else "not a recording of an irl run (no irl topics)")
        if why is not None:  # no output is left behind
            g.close()
            out.unlink(missing_ok=True)
            raise RecordingError(f"{path}: {why}")
        # The summary section repeats metadata and summary records of the data section;
        # the data section's records came first, so nothing was lost by stopping at Footer.
        w.finish()
    return Recovered(out, n["messages"], len(schemas), len(channels), n["metadata"],
                     n["attachments"], complete)


# -- scene: the views' channels added to a recording made without them ------------------------


def add_views(path: str | Path, out: str | Path | None = None) -> tuple[Path, int]:
    """A copy of the finished recording ``path`` with the views' channels (``/scene``,
    ``/plant/series``, ``/learning_curve``; ``services/view.py``) derived from its messages,
    as today's recorder writes them; returns the new file and the view messages added. Every
    record of the source is copied as it is (an unfinished file: ``irl replay recover``
    first)."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    from irl.services.view import VIEW_CHANNELS, RunView

    rec = check_recording(path)
    path = rec.path
    out = Path(out) if out else path.with_name(path.name.removesuffix(".mcap") + ".scene.mcap")
    if out.resolve() == path.resolve():
        raise RecordingError("scene: the output must differ from the input")
    if any(vc.topic in rec.channels for vc in VIEW_CHANNELS):
        raise RecordingError(f"{path} has the view channels already")
    view = RunView(RunConfig.from_recorded(rec.config))
    added = 0
    with open(path, "rb") as f, open(out, "wb") as g:
        reader = make_reader(f)
        try:
            summary = reader.get_summary()
        except McapError:
            summary = None
        if summary is None:
            g.close()
            out.unlink()
            raise RecordingError(f"{path} is unfinished: `irl replay recover` it first")
        w = Writer(g, compression=CompressionType.ZSTD)
        header = reader.get_header()
        w.start(profile=header.profile, library=header.library)
        schema_ids = {sid: w.register_schema(s.name, s.encoding, s.data)
                      for sid, s in summary.schemas.items()}
        channel_ids = {cid: w.register_channel(c.topic, c.message_encoding,
                                               schema_ids.get(c.schema_id, 0), dict(c.metadata))
                       for cid, c in summary.channels.items()}
        views: dict[str, int] = {}
        for vc in VIEW_CHANNELS:
            sid = w.register_schema(vc.schema_name, vc.schema_encoding, vc.schema_data)
            views[vc.topic] = w.register_channel(vc.topic, vc.message_encoding, sid)
        seq = dict.fromkeys(views, 0)
        for meta in reader.iter_metadata():
            w.add_metadata(meta.name, dict(meta.metadata))
        for att in reader.iter_attachments():
            w.add_attachment(att.create_time, att.log_time, att.name, att.media_type, att.data)
        for _schema, channel, m in reader.iter_messages(log_time_order=False):
            w.add_message(channel_ids[channel.id], log_time=m.log_time, data=m.data,
                          publish_time=m.publish_time, sequence=m.sequence)
            t = topic_of(channel.topic)
            if t is None:
                continue
            for topic, data in view.feed(t.model.model_validate_json(m.data), m.publish_time):
                w.add_message(views[topic], log_time=m.log_time, data=data,
                              publish_time=m.publish_time, sequence=seq[topic])
                seq[topic] += 1
                added += 1
        w.finish()
    return out, added


# -- publish: a recording back on the bus -------------------------------------------------


def publish(path: str | Path, *, speed: float = 1.0, run_id: str | None = None,
            base_port: int | None = None, wait_for: list[str] | None = None,
            topics: set[str] | None = None, progress=None, live=None) -> int:
    """Publish a recording's messages under ``irl/<run_id>/...`` (the header's run_id
    rewritten), with the recorded inter-message timing (``log_time``, the recorder's receipt
    time) divided by ``speed``; 0 = as fast as possible. Takes the launcher's slot of the
    embedded peer mesh (port base + 4). With ``live`` (a ``LiveConfig``) the same messages go
    to the live view as they are published. Returns the count published."""

    path = Path(path)
    rec = check_recording(path)
    if speed < 0:
        raise RecordingError("--speed must be >= 0")
    cfg = RunConfig.from_recorded(rec.config)
    data = cfg.model_dump(mode="json")
    data["run_id"] = run_id or cfg.run_id
    if base_port is not None:
        data["zenoh"]["base_port"] = base_port
    try:
        new = RunConfig.model_validate(data)  # a bad run id is an error before any bus
    except ValueError as e:
        raise RecordingError(f"--run-id / --base-port: {e.errors()[0]['msg']}") from None
    total = sum(rec.counts.values())
    out = progress if progress is not None else sys.stderr
    bus = Bus(new, "launcher")
    viewer = None
    if live is not None:
        from irl.services.live import LiveView, start_low

        viewer = start_low(lambda: LiveView(new, live.host, live.port, live.web_port))
        print(f"live view: Foxglove on {viewer.url}"
              + (f", the page on {viewer.web.url}" if viewer.web is not None else ""),
              file=out, flush=True)
    sent = 0
    try:
        if wait_for:
            if not bus.wait_alive(wait_for, timeout=30):
                raise RuntimeError(f"no {wait_for} on the bus of run {new.run_id}")
        else:
            time.sleep(1.0)  # let the peer links form
        t0 = first = None
        last_shown = time.monotonic()
        for _schema, channel, message in raw_run_messages(path):  # every segment, in order
            t = topic_of(channel.topic)
            if t is None or (topics is not None and t.suffix not in topics):
                continue
            if first is None:
                t0, first = time.monotonic(), message.log_time
            elif speed > 0:
                due = t0 + (message.log_time - first) / 1e9 / speed
                while (left := due - time.monotonic()) > 0:
                    time.sleep(min(left, 0.05))
            data = json.loads(message.data)
            data["run_id"] = new.run_id
            payload = json.dumps(data).encode()
            bus.put(t.suffix, payload)
            if viewer is not None:
                viewer.feed(channel.topic.replace(f"/{cfg.run_id}/", f"/{new.run_id}/", 1),
                            payload, t.model.model_validate(data), time.time_ns())
            sent += 1
            if time.monotonic() - last_shown > 2.0:
                last_shown = time.monotonic()
                print(f"published {sent}/{total} messages", file=out, flush=True)
        time.sleep(0.2)  # let the last ones leave before the session closes
    finally:
        if viewer is not None:
            viewer.close()
        bus.close()
    print(f"published {sent} messages as run {new.run_id}", file=out, flush=True)
    return sent
