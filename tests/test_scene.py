"""The plants as Foxglove scenes (core/plants/scene.py) and the views derived from a run's
messages (services/view.py): geometry where the state puts it, messages that decode under the
schema the channels advertise, the curve equal to the results' own."""

from __future__ import annotations

import json
import math

import jsonschema
import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from irl.core.metrics import step_weighted_curve
from irl.core.plants import scene
from irl.messages import Action, PlantState, TrialEvent
from irl.services.view import (
    CURVE_TOPIC,
    SCENE_TOPIC,
    SERIES_TOPIC,
    VIEW_CHANNELS,
    RunView,
)
from irl.tools.profiles import build_config


def decoder(schema_data: bytes, name: str):
    """The message class of ``name`` from a protobuf FileDescriptorSet, as Foxglove builds it
    from the schema a channel advertises."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema_data)
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


SCENE = next(vc for vc in VIEW_CHANNELS if vc.topic == SCENE_TOPIC)
SceneUpdate = decoder(SCENE.schema_data, SCENE.schema_name)


def entity_of(plant: str, x, params=None):
    msg = SceneUpdate.FromString(scene.scene(plant, x, params, "caption", 1_500_000_000).encode())
    (e,) = msg.entities
    assert e.frame_id == scene.FRAME
    assert (e.timestamp.seconds, e.timestamp.nanos) == (1, 500_000_000)
    assert [t.text for t in e.texts] == ["caption"]
    return e


@pytest.mark.parametrize("omega", [0.0, 0.3, -1.2, math.pi / 2, math.pi, 2.5])
@pytest.mark.parametrize("z", [0.0, 1.7, -2.0])
def test_the_cart_and_the_pole_are_where_the_state_puts_them(z, omega):
    params = build_config("cartpole-irawc").plant.params
    e = entity_of("cartpole", [z, 0.0, omega, 0.0], params)
    track, pole = e.lines
    (p0, p1) = pole.points
    assert (p0.x, p0.z) == pytest.approx((z, scene.CART_H))
    # 2 l from the pivot, clockwise from the upward vertical (omega = 0 is up)
    assert p1.x - p0.x == pytest.approx(2 * params.l * math.sin(omega))
    assert p1.z - p0.z == pytest.approx(2 * params.l * math.cos(omega))
    *bounds, cart = e.cubes
    assert cart.pose.position.x == pytest.approx(z)
    assert sorted(b.pose.position.x for b in bounds) == pytest.approx([-params.z_max,
                                                                       params.z_max])
    assert min(p.x for p in track.points) < -params.z_max < params.z_max < max(
        p.x for p in track.points)


def test_the_arm_ends_in_its_load_where_the_three_angles_put_it():
    a = [0.4, -1.1, 2.9]
    e = entity_of("weightlifting", a + [0.0] * 3)
    (links,) = e.lines
    end = (sum(math.sin(v) for v in a), sum(math.cos(v) for v in a))
    assert (links.points[-1].x, links.points[-1].z) == pytest.approx(end)
    load = e.spheres[-1]
    assert (load.pose.position.x, load.pose.position.z) == pytest.approx(end)
    assert len(e.spheres) == 4  # the base, two elbows, the load


def test_mimo_shows_each_output_against_its_reference():
    x = [0.5, -3.0, 0.1, 0.8, -0.2]
    e = entity_of("mimo", x)
    heights = [c.size.z * np.sign(c.pose.position.z) for c in e.cubes]
    assert heights == pytest.approx([0.5, -2.0])  # clipped to the plot's [-2, 2], as draw.py
    assert [ln.points[0].z for ln in e.lines] == pytest.approx([0.8, -0.2])


def state(step, trial, trial_step, x, reward=None, **kw) -> PlantState:
    return PlantState(run_id="r", seq=step, plant_time=0.1 * step, wall_time=0.0, step=step,
                      trial=trial, trial_step=trial_step, x=x, reward=reward, **kw)


def test_the_series_carry_the_plants_names_and_the_caption_the_weights_version():
    cfg = build_config("mimo-irawc")
    view = RunView(cfg)
    first = dict(view.feed(state(0, 0, 0, [0.1, 0.2, 0.0, 0.3, 0.4]), 0))
    assert set(json.loads(first[SERIES_TOPIC])["values"]) == {"z1", "z2", "ref1", "ref2"}
    view.feed(Action(run_id="r", seq=0, plant_time=0, wall_time=0, step=0, u=[0.5, -0.5],
                     theta=[0.0, 0.0], logphi=0.0, weights_version=7), 0)
    out = dict(view.feed(state(1, 0, 1, [0.1, 0.2, 0.0, 0.3, 0.4], reward=-0.2), 0))
    values = json.loads(out[SERIES_TOPIC])["values"]
    assert values == {"z1": 0.1, "z2": 0.2, "ref1": 0.3, "ref2": 0.4, "reward": -0.2}
    assert set(values) <= set(scene.SERIES_NAMES["mimo"])
    caption = SceneUpdate.FromString(out[SCENE_TOPIC]).entities[0].texts[0].text
    assert caption == "trial 1  step 1  reward -0.200  weights v7"


def test_every_view_message_is_valid_under_its_channels_schema():
    cfg = build_config("cartpole-irawc")
    view = RunView(cfg)
    schemas = {vc.topic: json.loads(vc.schema_data) for vc in VIEW_CHANNELS
               if vc.schema_encoding == "jsonschema"}
    out = view.feed(state(0, 0, 0, [0.0, 0.0, 3.0, 0.0]), 0)
    out += view.feed(state(1, 0, 1, [0.1, 0.0, 2.9, 0.0], reward=-0.9, force=3.0), 0)
    out += view.feed(TrialEvent(run_id="r", seq=0, plant_time=0.1, wall_time=0, kind="end",
                                trial=0, steps=1, total_reward=-0.9), 0)
    assert {t for t, _ in out} == {SCENE_TOPIC, SERIES_TOPIC, CURVE_TOPIC}
    for topic, data in out:
        if topic == SCENE_TOPIC:
            SceneUpdate.FromString(data)
        else:
            jsonschema.validate(json.loads(data), schemas[topic])


def test_the_curve_is_the_step_weighted_average_the_results_report():
    rng = np.random.default_rng(3)
    rewards, steps = rng.normal(size=25).tolist(), rng.integers(1, 300, size=25).tolist()
    view = RunView(build_config("cartpole-irawc"))
    points = [view.point(TrialEvent(run_id="r", seq=i, plant_time=i, wall_time=0, kind="end",
                                    trial=i, steps=s, total_reward=r))
              for i, (r, s) in enumerate(zip(rewards, steps, strict=True))]
    assert [p.trial for p in points] == list(range(1, 26))
    assert [p.window for p in points][:11] == [*range(1, 11), 10]
    assert [p.average for p in points[9:]] == pytest.approx(
        step_weighted_curve(rewards, steps, 10).tolist())
    assert points[0].average == pytest.approx(rewards[0] / steps[0])
