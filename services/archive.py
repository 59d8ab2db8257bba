"""A state dict on disk: the npz archive the learner's checkpoint and a lockstep run's
checkpoint are written in.

A state dict (core/state.py) is flat: arrays and JSON values. The archive holds its arrays as
``.npy`` members and a JSON header (member ``__header__``, a string) with the format's name and
version, the numpy / torch / irl versions, the caller's fields, the state's JSON values and a
SHA-256 of all of it. It is written to a temporary file and renamed, so a reader sees the old
archive or the new one, never half of one; with ``fsync`` the new one is on the disk before it
replaces the old, and the rename after. Nothing is unpickled (``allow_pickle=False``): a file
that is not such an archive, is cut short, fails its hash (damaged, or altered without
recomputing it: the hash is a check, not a signature) or is of another format or version raises
``ArchiveError``, one line naming the file.
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

HEADER = "__header__"  # the npz member holding the JSON header


class ArchiveError(ValueError):
    """An archive that cannot be read back (damaged, tampered, another format): one line."""


def write_archive(path: Path, fmt: str, version: int, fields: dict[str, Any],
                  state: dict[str, Any], fsync: bool = False) -> None:
    """``state`` (a state dict) with the header ``fields`` into ``path``, as the module says."""
    import torch

    arrays = {k: v for k, v in state.items() if isinstance(v, np.ndarray)}
    header = {
        "format": fmt, "version": version, **fields,
        "packages": {"numpy": np.__version__, "torch": torch.__version__, "irl": irl_version()},
        "state": {k: v for k, v in state.items() if k not in arrays},
    }
    header["sha256"] = _digest(header, arrays)
    tmp = path.with_name(path.name + ".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_STORED) as z:  # what np.savez writes
        for k, v in {HEADER: np.array(json.dumps(header)), **arrays}.items():
            with z.open(k + ".npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, v, allow_pickle=False)
    if fsync:
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
    os.replace(tmp, path)
    if fsync:
        fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def read_archive(path: Path, fmt: str, version: int, kinds: dict[str, type],
                 what: str = "checkpoint") -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The header and arrays of an intact archive of format ``fmt`` and ``version`` whose header
    has the fields ``kinds`` (name: type); else ArchiveError, its line starting with ``what``
    and the path. ``header["state"] | arrays`` is the state dict."""

    def bad(reason: str) -> ArchiveError:
        return ArchiveError(f"{what} {path}: {reason}")

    try:
        with open(path, "rb") as f:
            magic = f.read(4)
    except OSError as e:
        raise bad(f"unreadable ({_line(e)})") from None
    if magic != b"PK\x03\x04":
        raise bad(f"not an npz archive (not read: a {what} is never unpickled)")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        if HEADER not in arrays:
            raise bad("no header")
        header = json.loads(str(arrays.pop(HEADER)))
    except ArchiveError:
        raise
    except Exception as e:  # a cut or altered archive, an object array, a header not JSON
        raise bad(f"unreadable ({type(e).__name__}: {_line(e)})") from None
    if not isinstance(header, dict) or header.get("format") != fmt:
        raise bad(f"not an {fmt} file")
    if header.get("version") != version:
        raise bad(f"format version {header.get('version')!r}; this irl reads {version}")
    if header.get("sha256") != _digest(header, arrays):
        raise bad("SHA-256 mismatch: damaged or altered")
    if any(not isinstance(header.get(k), t) for k, t in {**kinds, "state": dict}.items()) or \
            not all(isinstance(a, np.ndarray) for a in arrays.values()) or \
            set(header["state"]) & set(arrays):
        raise bad("malformed header")
    return header, arrays


def _digest(header: dict[str, Any], arrays: dict[str, np.ndarray]) -> str:
    """SHA-256 of the header (but its hash) and of every array's name, dtype, shape and bytes."""
    h = hashlib.sha256(json.dumps({k: v for k, v in header.items() if k != "sha256"},
                                  sort_keys=True).encode())
    for k in sorted(arrays):
        a = np.ascontiguousarray(arrays[k])
        h.update(json.dumps([k, a.dtype.str, list(a.shape)]).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def irl_version() -> str:
    try:
        return metadata.version("intensive-rl")
    except metadata.PackageNotFoundError:
        return "unknown"


def _line(e: BaseException) -> str:
    return " ".join(str(e).split()) or type(e).__name__
