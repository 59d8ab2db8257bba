"""``irl router``: a Zenoh router hosted in Python (zenohd is not needed).

Opens one session in router mode from a JSON5 config (deploy/zenoh/router.json5, or
deploy/zenoh/tls/router.json5 for TLS with mutual authentication and access control), prints
one line once it listens, and routes until SIGINT/SIGTERM. It knows nothing of runs: any
number of runs, told apart by their run ids in the keys, can share it.
"""

from __future__ import annotations

import json
import re
import signal
import sys
import threading
from pathlib import Path

import zenoh

from irl.core.config import ConfigError


def router_config(path: str, listen: list[str] | None = None) -> zenoh.Config:
    """The file's config in router mode; ConfigError (one line) if missing or invalid."""
    if not Path(path).is_file():
        raise ConfigError(f"--config: no Zenoh config file {path}")
    try:
        conf = zenoh.Config.from_file(path)
        mode = conf.get_json("mode")
        if mode not in ("null", '"router"'):
            raise ConfigError(f"--config: {path} sets mode {mode}, a router needs \"router\"")
        conf.insert_json5("mode", '"router"')
        if listen:
            conf.insert_json5("listen/endpoints", json.dumps(listen))
    except ConfigError:
        raise
    except Exception as e:  # zenoh's ZError: a multi-line message with a source location
        why = re.sub(r" at /\S+", "", " ".join(str(e).split()))[:200]
        raise ConfigError(f"--config: {path} is not a valid Zenoh config: {why}") from None
    return conf


def serve(path: str, listen: list[str] | None = None, out=sys.stdout) -> None:
    conf = router_config(path, listen)
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, lambda *_: done.set())
    try:
        session = zenoh.open(conf)
    except Exception as e:  # e.g. the port is taken, or a certificate file is unreadable
        why = re.sub(r" at /\S+", "", " ".join(str(e).split()))[:200]
        raise RuntimeError(f"router did not start: {why}") from None
    try:
        endpoints = conf.get_json("listen/endpoints")
        print(f"router {session.info.zid()} listening on {endpoints} ({path})",
              file=out, flush=True)
        while not done.wait(0.5):
            pass
    finally:
        session.close()
        print("router stopped", file=out, flush=True)
