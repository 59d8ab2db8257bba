"""Profiles (TOML files in deploy/profiles/) to a validated RunConfig, with one-line errors."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from irl.core.config import ConfigError, RunConfig, error_line
from irl.deploy import PROFILE_DIR

DEFAULT_PROFILE = "cartpole-irawc"


CLEAR = object()  # an override value that removes the profile's setting (back to default)


def resolve_profile(name_or_path: str) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.exists():
            raise ConfigError(f"profile file {p} does not exist")
        return p
    p = PROFILE_DIR / f"{name_or_path}.toml"
    if not p.exists():
        known = sorted(q.stem for q in PROFILE_DIR.glob("*.toml"))
        raise ConfigError(f"unknown profile {name_or_path!r}; known: {', '.join(known)}")
    return p


def _set(d: dict[str, Any], dotted: str, value: Any) -> None:
    *path, last = dotted.split(".")
    for part in path:
        d = d.setdefault(part, {})
    d[last] = value


def build_config(profile: str | None, overrides: dict[str, Any] | None = None) -> RunConfig:
    data: dict[str, Any] = {}
    if profile is not None:
        path = resolve_profile(profile)
        try:
            data = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(f"{path}: not valid TOML: {e}") from None
    return config_from(data, overrides)


def config_from(data: dict[str, Any], overrides: dict[str, Any] | None = None) -> RunConfig:
    """A config dict (a profile's, a recording's) with ``overrides`` applied, validated."""
    import copy

    data = copy.deepcopy(data)
    for k, v in (overrides or {}).items():
        if v is CLEAR:
            _set(data, k, None)
        elif v is not None:
            _set(data, k, v)
    try:
        return RunConfig.model_validate(data)
    except ValidationError as e:
        raise ConfigError(error_line(e)) from None


def parse_set(items: list[str]) -> dict[str, Any]:
    """``--set algorithm.minibatch=64`` values, parsed as TOML scalars when possible."""
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--set expects key=value, got {item!r}")
        k, v = item.split("=", 1)
        try:
            out[k.strip()] = tomllib.loads(f"v = {v}")["v"]
        except tomllib.TOMLDecodeError:
            out[k.strip()] = v
    return out
