"""The views' channels of a run, derived from its messages: the plant as a Foxglove scene, the
plant's plot-ready values and the learning curve. The recorder writes them into the MCAP file
(``record.view``), the live Foxglove server streams them (``services/live.py``) and
``irl replay scene`` adds them to an older recording; all three feed ``RunView`` the run's
messages in order and write what it returns.

Their topics do not name the run, so one Foxglove layout (``deploy/foxglove/irl.json``) shows
any run, live or recorded:

* ``/scene``: ``foxglove.SceneUpdate`` (protobuf, the foxglove-sdk's own schema), one per
  plant state, drawn by ``core/plants/scene.py``;
* ``/plant/series``: ``PlantSeries`` (JSON), one per plant state;
* ``/learning_curve``: ``CurvePoint`` (JSON), one per finished trial.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from foxglove.messages import SceneUpdate
from pydantic import BaseModel

from irl.core.config import RunConfig
from irl.core.metrics import step_weighted_curve
from irl.core.plants import scene as plant_scene
from irl.core.plants.scene import SERIES_NAMES  # noqa: F401 - the names a layout may plot
from irl.messages import Action, CurvePoint, PlantSeries, PlantState, TrialEvent

SCENE_TOPIC = "/scene"
SERIES_TOPIC = "/plant/series"
CURVE_TOPIC = "/learning_curve"
CURVE_WINDOW = 10  # trials in the curve's step-weighted average, as the progress lines


@dataclass(frozen=True)
class ViewChannel:
    """A view channel as MCAP and the Foxglove server both describe it."""

    topic: str
    message_encoding: str  # "protobuf" | "json"
    schema_name: str
    schema_encoding: str  # "protobuf" | "jsonschema"
    schema_data: bytes


def _json_channel(topic: str, model: type[BaseModel]) -> ViewChannel:
    return ViewChannel(topic, "json", f"irl.{model.__name__}", "jsonschema",
                       json.dumps(model.model_json_schema()).encode())


def _scene_channel() -> ViewChannel:
    s = SceneUpdate.get_schema()
    return ViewChannel(SCENE_TOPIC, s.encoding, s.name, s.encoding, s.data)


VIEW_CHANNELS: tuple[ViewChannel, ...] = (
    _scene_channel(),
    _json_channel(SERIES_TOPIC, PlantSeries),
    _json_channel(CURVE_TOPIC, CurvePoint),
)


class RunView:
    """Turns a run's messages, fed in order, into the view channels' messages.

    A plant state gives a scene (captioned with trial, step, reward and the weights version of
    the newest action seen) and its series; a trial's end gives a point of the curve. An
    action only updates the next caption."""

    def __init__(self, cfg: RunConfig) -> None:
        self.plant = cfg.plant.name
        self.params = cfg.plant.params if self.plant == "cartpole" else None
        self.version: int | None = None  # the newest action's weights version
        self.rewards: list[float] = []
        self.steps: list[int] = []

    def feed(self, msg: BaseModel, stamp_ns: int) -> list[tuple[str, bytes]]:
        """(view topic, encoded message) for ``msg``, stamped ``stamp_ns`` (the scene's)."""
        if isinstance(msg, Action):
            self.version = msg.weights_version
            return []
        if isinstance(msg, PlantState):
            return self.state(msg, stamp_ns)
        if isinstance(msg, TrialEvent) and msg.kind == "end":
            return [(CURVE_TOPIC, self.point(msg).model_dump_json().encode())]
        return []

    def state(self, msg: PlantState, stamp_ns: int) -> list[tuple[str, bytes]]:
        reward = "" if msg.reward is None else f"  reward {msg.reward:+.3f}"
        weights = "" if self.version is None else f"  weights v{self.version}"
        caption = f"trial {msg.trial + 1}  step {msg.trial_step}{reward}{weights}"
        sc = plant_scene.scene(self.plant, msg.x, self.params, caption, stamp_ns)
        values = plant_scene.series(self.plant, msg.x, msg.reward, msg.force)
        series = PlantSeries(trial=msg.trial, step=msg.step, plant_time=msg.plant_time,
                             values=values)
        return [(SCENE_TOPIC, sc.encode()), (SERIES_TOPIC, series.model_dump_json().encode())]

    def point(self, ev: TrialEvent) -> CurvePoint:
        self.rewards.append(ev.total_reward)
        self.steps.append(ev.steps)
        w = min(CURVE_WINDOW, len(self.rewards))
        avg = step_weighted_curve(self.rewards[-w:], self.steps[-w:], w)[-1]
        return CurvePoint(trial=len(self.rewards), steps=ev.steps,
                          reward_per_step=ev.total_reward / max(ev.steps, 1),
                          average=float(avg), window=w, plant_time=ev.plant_time)
