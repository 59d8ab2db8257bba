"""Reading the tools' JSON inputs (``irl train``'s run and weights files): a file that is
missing, unreadable or not JSON is a ConfigError of one line, which the ``irl`` command prints."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from irl.core.config import ConfigError


def read_json(path: str | Path, what: str) -> dict[str, Any]:
    """The JSON object in ``path``; ``what`` names the kind of file expected, for the error."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file ({what} expected)") from None
    except OSError as e:
        raise ConfigError(f"{path}: cannot read it: {e.strerror}") from None
    if not data.strip():
        raise ConfigError(f"{path} is empty, not {what}")
    try:
        d = json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ConfigError(f"{path} is not {what}: not JSON ({e})") from None
    if not isinstance(d, dict):
        raise ConfigError(f"{path} is not {what}: not a JSON object")
    return d


def not_of_kind(path: str | Path, what: str, e: Exception) -> ConfigError:
    """The error for a JSON file that lacks what ``what`` holds (a KeyError, a TypeError, a
    config that does not validate ...): one line."""
    why = f"no {e}" if isinstance(e, KeyError) else str(e).splitlines()[0]
    return ConfigError(f"{path} is not {what}: {why}")
