"""The one definition of every message on the bus, shared by all processes, the recorder and
the replay tool. A message is the JSON of its pydantic model; the same bytes travel on Zenoh and
are stored in MCAP, under the model's JSON Schema.
"""

from irl.messages.models import (
    Action,
    CurvePoint,
    Header,
    LearnerStats,
    PlantSeries,
    PlantState,
    PolicyWeights,
    ProcessEvent,
    RunMeta,
    TransitionMsg,
    TrialEvent,
)
from irl.messages.topics import (
    PROCESSES,
    SCHEMA_VERSION,
    SERVICES,
    TOPICS,
    Process,
    Topic,
    alive_key,
    key,
    topic_of,
)

__all__ = [
    "PROCESSES",
    "SCHEMA_VERSION",
    "SERVICES",
    "TOPICS",
    "Action",
    "CurvePoint",
    "Header",
    "LearnerStats",
    "PlantSeries",
    "PlantState",
    "PolicyWeights",
    "Process",
    "ProcessEvent",
    "RunMeta",
    "Topic",
    "TransitionMsg",
    "TrialEvent",
    "alive_key",
    "key",
    "topic_of",
]
