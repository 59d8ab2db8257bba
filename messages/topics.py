"""Key-expression layout: ``irl/<run_id>/<process>/<topic>``.

Liveliness tokens: ``irl/<run_id>/alive/<process>``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

from pydantic import BaseModel

from irl.messages.models import (
    Action,
    LearnerStats,
    PlantState,
    PolicyWeights,
    ProcessEvent,
    RunMeta,
    TransitionMsg,
    TrialEvent,
)

ROOT = "irl"
# The processes of a run, in the embedded mesh's port order (port base + index) and the
# launcher's start order; the launcher itself comes last and is no service of the run.
Process = Literal["recorder", "learner", "explorer", "plant", "launcher"]
PROCESSES: tuple[str, ...] = get_args(Process)
SERVICES: tuple[str, ...] = PROCESSES[:-1]
# Bumped when any message model changes incompatibly; a subscriber rejects other versions.
SCHEMA_VERSION = 1


@dataclass(frozen=True)
class Topic:
    process: str
    name: str
    model: type[BaseModel]

    @property
    def suffix(self) -> str:
        return f"{self.process}/{self.name}"

    @property
    def schema(self) -> str:
        """The schema id sent as the Zenoh encoding's schema: ``irl.<Model>/<version>``."""
        return f"irl.{self.model.__name__}/{SCHEMA_VERSION}"

    @property
    def encoding(self) -> str:
        """The Zenoh encoding of every sample on this topic."""
        return f"application/json;{self.schema}"


TOPICS: dict[str, Topic] = {
    t.suffix: t
    for t in (
        Topic("plant", "state", PlantState),
        Topic("plant", "trial", TrialEvent),
        Topic("explorer", "action", Action),
        Topic("explorer", "transition", TransitionMsg),
        Topic("learner", "weights", PolicyWeights),
        Topic("learner", "stats", LearnerStats),
        Topic("recorder", "meta", RunMeta),
        Topic("launcher", "process", ProcessEvent),
    )
}


def key(run_id: str, suffix: str) -> str:
    if suffix not in TOPICS:
        raise KeyError(f"unknown topic {suffix!r}")
    return f"{ROOT}/{run_id}/{suffix}"


def alive_key(run_id: str, process: str = "*") -> str:
    return f"{ROOT}/{run_id}/alive/{process}"


def topic_of(key_expr: str) -> Topic | None:
    """The Topic of a concrete key ``irl/<run>/<process>/<name>``, or None."""
    parts = key_expr.split("/")
    if len(parts) != 4 or parts[0] != ROOT:
        return None
    return TOPICS.get(f"{parts[2]}/{parts[3]}")
