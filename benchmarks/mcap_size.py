"""Where an MCAP recording's bytes per step go, and what other writer settings would make of
the same messages (issue 12's 400 B per step).

    python -m benchmarks.mcap_size [FILE] [--trials 15]

Without FILE, records a lockstep cart-pole IRAWC run of ``--trials`` trials first (the
recorder's defaults: zstd chunks flushed every 0.5 s, message indexes, the views' channels).
Prints each channel's compressed bytes per step, the message indexes' share, and the file's
bytes per step rewritten with the same messages, chunked as the recorder chunks them, under: the
recorder's settings; no message indexes; zstd levels 9 and 19 (the mcap writer uses 3).

Then the weights channel's floor, for a realtime recording (which keeps every version, as a
replay cannot relearn them): its versions compressed as a stream (zstd 19, one frame per the
recorder's 0.5 s chunk) as a JSON list of the numbers, as float64 bytes, and as the XOR of each
version's float64 bits with the previous version's (what changes between versions; every bit
kept, as a bit-exact replay needs).
"""

from __future__ import annotations

import argparse
import io
import json
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import zstandard
from mcap import writer as mcap_writer
from mcap.reader import make_reader
from mcap.writer import IndexType, Writer


def _record(trials: int) -> Path:
    from irl.services.launcher import launch
    from irl.tools.profiles import CLEAR, build_config
    from tests.conftest import free_port_block

    cfg = build_config("cartpole-irawc", {
        "run_id": "mcap-size", "recordings_dir": tempfile.mkdtemp(), "stop.trials": trials,
        "stop.average": CLEAR, "zenoh.base_port": free_port_block()})
    return launch(cfg, quiet=True).recording


def _read(path: Path):
    with open(path, "rb") as f:
        schemas, channels, msgs = {}, {}, []
        for sch, ch, m in make_reader(f).iter_messages(log_time_order=False):
            schemas[sch.id] = sch
            channels[ch.id] = (ch, sch.id)
            msgs.append((ch.id, m))
    return schemas, channels, msgs


def _rewrite(schemas, channels, msgs, index: IndexType, level: int) -> int:
    """Bytes of the same messages written again; chunks cut where the recorder's 0.5 s
    flushes cut them (by log time)."""

    class Zstd:  # the mcap writer compresses with zstandard.compress (level 3)
        @staticmethod
        def compress(data: bytes) -> bytes:
            return zstandard.ZstdCompressor(level=level).compress(data)

    saved, mcap_writer.zstandard = mcap_writer.zstandard, Zstd
    try:
        out = io.BytesIO()
        w = Writer(out, index_types=index)
        w.start()
        sid = {k: w.register_schema(s.name, s.encoding, s.data) for k, s in schemas.items()}
        cid = {k: w.register_channel(c.topic, c.message_encoding, sid[s])
               for k, (c, s) in channels.items()}
        chunk_end = None
        for c, m in msgs:
            if chunk_end is None:
                chunk_end = m.log_time + 500_000_000
            elif m.log_time >= chunk_end:
                w.flush()
                chunk_end = m.log_time + 500_000_000
            w.add_message(cid[c], m.log_time, m.data, m.publish_time, m.sequence)
        w.finish()
        return len(out.getvalue())
    finally:
        mcap_writer.zstandard = saved


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("file", nargs="?", type=Path)
    ap.add_argument("--trials", type=int, default=15)
    a = ap.parse_args()
    path = a.file or _record(a.trials)
    schemas, channels, msgs = _read(path)
    steps = sum(1 for c, _m in msgs if channels[c][0].topic.endswith("/plant/state"))
    by = defaultdict(list)
    for c, m in msgs:
        by[channels[c][0].topic].append(m.data)
    print(f"{path}: {path.stat().st_size / steps:.0f} B per step as recorded, {steps} steps, "
          f"{len(msgs) / steps:.1f} messages per step")
    for topic, data in sorted(by.items(), key=lambda kv: -sum(map(len, kv[1]))):
        z = len(zstandard.ZstdCompressor().compress(b"".join(data)))
        print(f"  {topic:<36} raw {sum(map(len, data)) / steps:7.1f}  zstd {z / steps:6.1f} "
              "B per step")
    print(f"  message indexes: {16 * len(msgs) / steps:.0f} B per step (16 B per message, "
          "uncompressed, after each chunk)")
    for label, index, level in (("the recorder's (message indexes, zstd 3)", IndexType.ALL, 3),
                                ("zstd 9", IndexType.ALL, 9),
                                ("no message indexes, zstd 3", IndexType.CHUNK, 3),
                                ("no message indexes, zstd 9", IndexType.CHUNK, 9),
                                ("no message indexes, zstd 19", IndexType.CHUNK, 19)):
        t = time.perf_counter()
        size = _rewrite(schemas, channels, msgs, index, level)
        print(f"  rewritten, {label:<42} {size / steps:6.0f} B per step "
              f"({time.perf_counter() - t:.2f} s to write)")

    weights = [(m.log_time, json.loads(m.data)["weights"]) for c, m in msgs
               if channels[c][0].topic.endswith("/learner/weights")]
    if len(weights) > 1:
        weights_floor(weights, steps)


def weights_floor(weights: list[tuple[int, list[float]]], steps: int) -> None:
    """The weights' bytes per step under three encodings, each compressed per 0.5 s chunk."""
    w = np.array([v for _t, v in weights], dtype=np.float64)
    bits = w.view(np.uint64)
    xor = np.vstack([bits[:1], bits[1:] ^ bits[:-1]])
    chunk = np.array([t for t, _v in weights]) // 500_000_000
    z = zstandard.ZstdCompressor(level=19)
    json_rows = [json.dumps(v).encode() for _t, v in weights]

    def size(rows) -> float:
        out = 0
        for k in np.unique(chunk):
            out += len(z.compress(b"".join(r for r, c in zip(rows, chunk, strict=True)
                                           if c == k)))
        return out / steps

    zero = (xor == 0).mean()
    lead = np.array([(int(x).bit_length() + 7) // 8 for x in xor[1:].ravel()])
    print(f"  weights: {len(w)} versions ({len(w) / steps:.2f} per step) of {w.shape[1]} "
          f"float64; between versions {zero:.1%} of them unchanged, the XOR of the changed "
          f"ones {lead[lead > 0].mean():.2f} significant bytes of 8 on average")
    for label, rows in (("the weights as a JSON list", json_rows),
                        ("float64 bytes", [r.tobytes() for r in w]),
                        ("XOR with the previous version", [r.tobytes() for r in xor])):
        print(f"    {label:<32} zstd 19 per chunk: {size(rows):7.1f} B per step")


if __name__ == "__main__":
    main()
