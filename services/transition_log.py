"""The learner store's transition log: every TransitionMsg in an append-only binary file, each
float64 kept bit for bit, about 64 B a cart-pole transition (its JSON line was 476 B).

The file is a header line, then records::

    IRLT <JSON: format version, run_id, state_dim, action_dim, dt> \\n
    flags:u8 | body | crc32:u32le                      (one record; the CRC covers flags, body)

A compact record's body, in this order (integers are LEB128 varints, floats little-endian
float64, "prev" is the record before it in the file):

* unless NEXT: seq, step, trial and weights_version as zigzag deltas from prev's;
  NEXT means seq + 1, step + 1, the same trial, weights_version + 1 (a lockstep run's usual step);
* unless TIME: plant_time; TIME means plant_time == (step + 1) * dt, the time of x_{t+1}, which
  is what the explorer stamps on a transition;
* wall_time: its float64 bits XOR prev's (consecutive sends share the high bits: 2-3 bytes);
* if X: x; without X, x is prev's x_next (a trial's transitions chain: only its first has X);
* x_next as XOR with x, Gorilla-style (a state moves little in a period, so the XOR of the two
  float64 patterns mostly begins with a zero byte): a nibble per coordinate, the XOR's leading
  zero bytes, then its remaining low bytes;
* u, r, logphi;
* if LABEL: the label's length, the label and label_logphi (the labelled family, 6.4).

A message the compact form cannot hold (another run id or shape, one of label / label_logphi
without the other) is a JSON record: flags = JSON, body = length and the message's JSON.

A record cut short or failing its CRC ends what can be read (``decode`` returns where): the
learner cuts a torn tail off before appending (a crash mid-write), and every transition is also
in the run's MCAP. The decoder's state is the previous record, so nothing after a damaged
record is trusted.
"""

from __future__ import annotations

import json
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

from pydantic import ValidationError

from irl.messages import TransitionMsg

MAGIC = b"IRLT "
VERSION = 1

JSON, X, NEXT, TIME, LABEL, TERMINAL, TRUNCATED = (1 << i for i in range(7))
_F64 = struct.Struct("<d")
_CRC = struct.Struct("<I")
_BITS = struct.Struct("<Q")


class LogError(ValueError):
    """A file that is not a transition log of this format: one line naming it."""


@dataclass
class _Prev:
    """The decoder's (and encoder's) memory: the last record's fields a record is coded against."""

    seq: int = -1
    step: int = -1
    trial: int = 0
    weights_version: int = -1
    wall_bits: int = 0
    x_next: list[float] | None = None
    x_next_bytes: bytes = b""  # compared bitwise: 0.0 == -0.0, but both must come back as sent


@dataclass
class Header:
    run_id: str
    state_dim: int
    action_dim: int
    dt: float
    version: int = VERSION

    def encode(self) -> bytes:
        return MAGIC + json.dumps({"version": self.version, "run_id": self.run_id,
                                   "state_dim": self.state_dim, "action_dim": self.action_dim,
                                   "dt": self.dt}).encode() + b"\n"

    @classmethod
    def decode(cls, line: bytes, path: Path | str = "") -> Header:
        if not line.startswith(MAGIC) or not line.endswith(b"\n"):
            raise LogError(f"{path}: not an irl transition log")
        try:
            h = json.loads(line[len(MAGIC):])
            out = cls(str(h["run_id"]), int(h["state_dim"]), int(h["action_dim"]),
                      float(h["dt"]), int(h["version"]))
        except (ValueError, KeyError, TypeError):
            raise LogError(f"{path}: damaged transition log header") from None
        if out.version != VERSION:
            raise LogError(f"{path}: transition log version {out.version}; this irl reads "
                           f"{VERSION}")
        return out


# -- varints --------------------------------------------------------------------------------
def _uvarint(n: int, out: bytearray) -> None:
    while n > 0x7F:
        out.append((n & 0x7F) | 0x80)
        n >>= 7
    out.append(n)


def _zigzag(n: int) -> int:
    return (n << 1) if n >= 0 else ((-n) << 1) - 1


def _read_uvarint(b: bytes, i: int) -> tuple[int, int]:
    n = shift = 0
    while True:
        c = b[i]  # IndexError: cut short
        i += 1
        n |= (c & 0x7F) << shift
        if c < 0x80:
            return n, i
        shift += 7


def _unzigzag(n: int) -> int:
    return (n >> 1) if not n & 1 else -((n + 1) >> 1)


# -- records --------------------------------------------------------------------------------
@dataclass
class Encoder:
    header: Header
    prev: _Prev = field(default_factory=_Prev)

    def encode(self, m: TransitionMsg) -> bytes:
        h, p = self.header, self.prev
        body = bytearray()
        flags = 0
        compact = (m.run_id == h.run_id and len(m.x) == len(m.x_next) == h.state_dim
                   and len(m.u) == h.action_dim and (m.label is None) == (m.label_logphi is None))
        if not compact:
            js = m.model_dump_json().encode()
            _uvarint(len(js), body)
            body += js
            flags = JSON
        else:
            ints = (m.seq, m.step, m.trial, m.weights_version)
            if ints == (p.seq + 1, p.step + 1, p.trial, p.weights_version + 1):
                flags |= NEXT
            else:
                for new, old in zip(ints, (p.seq, p.step, p.trial, p.weights_version),
                                    strict=True):
                    _uvarint(_zigzag(new - old), body)
            if m.plant_time == (m.step + 1) * h.dt:
                flags |= TIME
            else:
                body += _F64.pack(m.plant_time)
            _uvarint(_BITS.unpack(_F64.pack(m.wall_time))[0] ^ p.wall_bits, body)
            xb = struct.pack(f"<{h.state_dim}d", *m.x)
            if xb != p.x_next_bytes:
                flags |= X
                body += xb
            _xor_pack(xb, struct.pack(f"<{h.state_dim}d", *m.x_next), body)
            body += struct.pack(f"<{h.action_dim + 2}d", *m.u, m.r, m.logphi)
            if m.label is not None:
                flags |= LABEL
                _uvarint(len(m.label), body)
                body += struct.pack(f"<{len(m.label) + 1}d", *m.label, m.label_logphi)
            flags |= TERMINAL * m.terminal | TRUNCATED * m.truncated
        _remember(p, m)
        rec = bytes([flags]) + body
        return rec + _CRC.pack(zlib.crc32(rec))


def _xor_pack(ref: bytes, new: bytes, out: bytearray) -> None:
    """``new``'s float64s as XOR with ``ref``'s: nibbles of leading zero bytes (two a byte,
    0-8), then each XOR's low bytes, little-endian."""
    nib, low = [], bytearray()
    for k in range(0, len(new), 8):
        d = int.from_bytes(ref[k:k + 8], "little") ^ int.from_bytes(new[k:k + 8], "little")
        n = (d.bit_length() + 7) // 8  # bytes that carry the difference
        nib.append(8 - n)
        low += d.to_bytes(n, "little")
    nib.append(0)  # an odd count's padding
    out += bytes(a | b << 4 for a, b in zip(nib[0::2], nib[1::2], strict=False))
    out += low


def _xor_unpack(ref: bytes, b: bytes, i: int) -> tuple[bytes, int]:
    """The inverse of ``_xor_pack`` at ``b[i:]``: the float64s' bytes and where it ends."""
    k = len(ref) // 8
    nb = (k + 1) // 2
    if i + nb > len(b):
        raise IndexError
    nib = [b[i + j // 2] >> (4 * (j % 2)) & 0xF for j in range(k)]
    i += nb
    out = bytearray()
    for j, z in enumerate(nib):
        n = 8 - z
        if n < 0 or i + n > len(b):
            raise ValueError("bad XOR width") if n < 0 else IndexError
        d = int.from_bytes(b[i:i + n], "little")
        i += n
        out += (int.from_bytes(ref[8 * j:8 * j + 8], "little") ^ d).to_bytes(8, "little")
    return bytes(out), i


def _remember(p: _Prev, m: TransitionMsg) -> None:
    p.seq, p.step, p.trial, p.weights_version = m.seq, m.step, m.trial, m.weights_version
    p.wall_bits = _BITS.unpack(_F64.pack(m.wall_time))[0]
    p.x_next = m.x_next
    p.x_next_bytes = struct.pack(f"<{len(m.x_next)}d", *m.x_next)


def _decode_one(b: bytes, i: int, h: Header, p: _Prev) -> tuple[TransitionMsg, int]:
    """The record at ``b[i:]`` and where the next begins; IndexError / struct.error if cut
    short, ValueError if it fails its CRC or does not make a valid message."""
    start, flags = i, b[i]
    i += 1
    if flags & JSON:
        n, i = _read_uvarint(b, i)
        if i + n > len(b):
            raise IndexError
        js = b[i:i + n]
        i += n
    else:
        if flags & NEXT:
            seq, step, trial, ver = p.seq + 1, p.step + 1, p.trial, p.weights_version + 1
        else:
            d = []
            for _ in range(4):
                n, i = _read_uvarint(b, i)
                d.append(_unzigzag(n))
            seq, step, trial, ver = (p.seq + d[0], p.step + d[1], p.trial + d[2],
                                     p.weights_version + d[3])
        if flags & TIME:
            plant_time = (step + 1) * h.dt
        else:
            (plant_time,), i = _F64.unpack_from(b, i), i + 8
        n, i = _read_uvarint(b, i)
        wall_time = _F64.unpack(_BITS.pack(n ^ p.wall_bits))[0]
        sd, ad = h.state_dim, h.action_dim
        if flags & X:
            xb, i = b[i:i + 8 * sd], i + 8 * sd
        else:
            xb = p.x_next_bytes
        if len(xb) != 8 * sd:
            raise ValueError("a chained x with no record before it")
        x = list(struct.unpack(f"<{sd}d", xb))
        x_next_b, i = _xor_unpack(xb, b, i)
        x_next = list(struct.unpack(f"<{sd}d", x_next_b))
        v = struct.unpack_from(f"<{ad + 2}d", b, i)
        i += 8 * (ad + 2)
        label = label_logphi = None
        if flags & LABEL:
            n, i = _read_uvarint(b, i)
            lv = struct.unpack_from(f"<{n + 1}d", b, i)
            i += 8 * (n + 1)
            label, label_logphi = list(lv[:n]), lv[n]
    (crc,) = _CRC.unpack_from(b, i)
    if crc != zlib.crc32(b[start:i]):
        raise ValueError("CRC mismatch")
    i += 4
    if flags & JSON:
        m = TransitionMsg.model_validate_json(js)
    else:
        m = TransitionMsg(run_id=h.run_id, seq=seq, plant_time=plant_time, wall_time=wall_time,
                          step=step, trial=trial, x=x, u=list(v[:ad]), r=v[-2],
                          x_next=x_next, logphi=v[-1], terminal=bool(flags & TERMINAL),
                          truncated=bool(flags & TRUNCATED), weights_version=ver, label=label,
                          label_logphi=label_logphi)
    _remember(p, m)
    return m, i


@dataclass
class Decoded:
    header: Header | None
    messages: list[TransitionMsg]
    good: int  # bytes of the file that decoded: the header and whole, intact records
    size: int  # bytes read
    prev: _Prev = field(default_factory=_Prev)  # the last record's: where an encoder goes on
    starts: list[int] = field(default_factory=list)  # each record's offset in the file

    @property
    def torn(self) -> bool:
        return self.good != self.size


def decode(data: bytes, path: Path | str = "") -> Decoded:
    """Every record of a log's bytes up to the first one cut short or damaged."""
    if not data:
        return Decoded(None, [], 0, 0)
    end = data.find(b"\n")
    if end < 0:  # a header cut short: nothing was appended after it
        if MAGIC.startswith(data[:len(MAGIC)]):
            return Decoded(None, [], 0, len(data))
        raise LogError(f"{path}: not an irl transition log")
    header = Header.decode(data[:end + 1], path)
    p, out, starts, i = _Prev(), [], [], end + 1
    while i < len(data):
        try:
            m, j = _decode_one(data, i, header, p)
        except (IndexError, struct.error, ValueError, ValidationError):
            break
        out.append(m)
        starts.append(i)
        i = j
    return Decoded(header, out, i, len(data), p, starts)


def read_log(path: Path) -> Decoded:
    return decode(path.read_bytes() if path.exists() else b"", path)


def write_log(path: Path, messages: list[TransitionMsg], dt: float) -> None:
    """A new log of ``messages`` (to a temporary file, then renamed)."""
    tmp = path.with_name(path.name + ".tmp")
    with TransitionLog(tmp, dt, fresh=True) as log:
        for m in messages:
            log.append(m)
    tmp.replace(path)


class TransitionLog:
    """A log open for appending: what it held (``messages``, a torn tail cut off first), and
    ``append``, flushed to the OS at once (it survives the process's death) and fsynced within
    ``fsync_period_s`` (``sync``: a power cut). The header is written with the first record,
    from its run id and shapes."""

    def __init__(self, path: Path, dt: float, *, fresh: bool = False,
                 fsync_period_s: float | None = None) -> None:
        from irl.services.process import Fsync

        self.path, self.dt = Path(path), dt
        d = Decoded(None, [], 0, 0) if fresh else read_log(self.path)
        if d.torn:
            with open(self.path, "r+b") as f:
                f.truncate(d.good)
        self.messages, self.torn_bytes = d.messages, d.size - d.good
        self.encoder = Encoder(d.header, d.prev) if d.header is not None else None
        self._f = open(self.path, "wb" if fresh else "ab")  # noqa: SIM115 - closed in close()
        self.sync = Fsync(self._f, fsync_period_s)  # to the disk within its period

    def append(self, m: TransitionMsg) -> None:
        if self.encoder is None:
            header = Header(m.run_id, len(m.x), len(m.u), self.dt)
            self._f.write(header.encode())
            self.encoder = Encoder(header)
        self._f.write(self.encoder.encode(m))
        self._f.flush()
        self.sync.written()

    def close(self) -> None:
        self.sync.due(force=True)
        self._f.close()

    def __enter__(self) -> TransitionLog:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
