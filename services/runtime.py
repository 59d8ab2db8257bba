"""Process-level helpers: stop on SIGINT/SIGTERM, logging, loading a config file."""

from __future__ import annotations

import logging
import signal
import sys
from pathlib import Path

from core.config import RunConfig


class StopFlag:
    def __init__(self) -> None:
        self.set = False
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on_signal)

    def _on_signal(self, _sig, _frame) -> None:
        self.set = True

    def __call__(self) -> bool:
        return self.set


def setup_logging(process: str) -> logging.Logger:
    logging.basicConfig(
        level=logging.INFO, stream=sys.stderr,
        format=f"%(asctime)s {process:>8} %(levelname)s %(message)s",
    )
    return logging.getLogger(process)


def load_run_config(path: str | Path) -> RunConfig:
    return RunConfig.model_validate_json(Path(path).read_text())
