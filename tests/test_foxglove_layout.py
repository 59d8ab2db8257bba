"""deploy/foxglove/irl.json, the Foxglove layout of a run: it parses as an exported layout
(``configById`` and a ``layout`` tree of splits over its panel ids), every topic it names is one
of the run-independent view channels, and every plant value it plots is one some plant has."""

from __future__ import annotations

import json
import re
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYOUT = ROOT / "deploy" / "foxglove" / "irl.json"
# Keys whose value is a message path or a topic name, in the panels this layout uses (Plot:
# paths[].value, xAxisPath.value, xValuePath; Raw Messages: topicPath, diffTopicPath; 3D:
# the keys of topics).
PATH_KEYS = {"value", "xValuePath", "topicPath", "diffTopicPath", "topic"}


def _layout() -> dict[str, Any]:
    return json.loads(LAYOUT.read_text())


def _panel_ids(node: Any) -> Iterator[str]:
    """The panel ids at the leaves of a layout tree (a panel id, or a split of two)."""
    if isinstance(node, str):
        yield node
        return
    assert isinstance(node, dict), node
    assert node["direction"] in ("row", "column"), node
    assert 0 < node.get("splitPercentage", 50) < 100, node
    for side in ("first", "second"):
        yield from _panel_ids(node[side])


def _paths(config: Any) -> Iterator[str]:
    """Every message path or topic a panel's config names."""
    if isinstance(config, dict):
        for k, v in config.items():
            if k == "topics" and isinstance(v, dict):
                yield from v  # 3D: settings by topic name
            if k in PATH_KEYS and isinstance(v, str) and v:
                yield v
            yield from _paths(v)
    elif isinstance(config, list):
        for v in config:
            yield from _paths(v)


def _slashed(node: Any) -> Iterator[str]:
    """Every string (key or value) that starts as a topic does, wherever it is."""
    if isinstance(node, dict):
        for k, v in node.items():
            if k.startswith("/"):
                yield k
            yield from _slashed(v)
    elif isinstance(node, list):
        for v in node:
            yield from _slashed(v)
    elif isinstance(node, str) and node.startswith("/"):
        yield node


def _topic_of(path: str) -> str:
    """The topic a message path reads: up to its first field (``.``), filter ``{`` or slice."""
    return re.split(r"[.{\[]", path, maxsplit=1)[0]


def test_the_layout_is_an_exported_layout_over_its_panels():
    d = _layout()
    assert {"configById", "layout", "globalVariables", "userNodes", "playbackConfig"} <= set(d)
    ids = list(_panel_ids(d["layout"]))
    assert len(ids) == len(set(ids)), "a panel twice in the tree"
    assert set(ids) == set(d["configById"]), "panels in the tree and configs differ"
    types = sorted(i.split("!", 1)[0] for i in ids)
    assert types == ["3D", "Plot", "Plot", "RawMessages"]
    assert all(re.fullmatch(r"[A-Za-z0-9]+![A-Za-z0-9]+", i) for i in ids), ids


def test_the_layout_shows_the_scene_curve_and_series():
    from irl.services.view import CURVE_TOPIC, SCENE_TOPIC, SERIES_TOPIC

    conf = _layout()["configById"]
    three_d = next(c for i, c in conf.items() if i.startswith("3D!"))
    assert three_d["followTf"] == "plant" and three_d["topics"][SCENE_TOPIC]["visible"]
    cam = three_d["cameraState"]  # from -y onto the x-z plane: x to the right, z up
    assert cam["perspective"] and cam["phi"] == 90 and cam["thetaOffset"] % 360 == 0
    plots = {i: c for i, c in conf.items() if i.startswith("Plot!")}
    curve = next(c for c in plots.values() if c.get("xAxisVal") == "custom")
    assert curve["xAxisPath"]["value"] == f"{CURVE_TOPIC}.trial"
    assert f"{CURVE_TOPIC}.average" in [p["value"] for p in curve["paths"]]
    series = next(c for c in plots.values() if c is not curve)
    values = {p["value"].rsplit(".", 1)[1] for p in series["paths"]}
    assert {"z", "omega", "z1", "ref1", "z2", "ref2"} <= values
    raw = next(c for i, c in conf.items() if i.startswith("RawMessages!"))
    assert raw["topicPath"] == SERIES_TOPIC


def test_every_topic_is_a_view_channel_and_every_value_a_plants():
    from irl.services.view import CURVE_TOPIC, SCENE_TOPIC, SERIES_NAMES, SERIES_TOPIC

    conf = _layout()["configById"]
    paths = [p for c in conf.values() for p in _paths(c)]
    assert paths, "the layout names no topic"
    # No topic hides under a key the checks below do not read.
    assert set(_slashed(conf)) <= set(paths), set(_slashed(conf)) - set(paths)
    for p in paths:
        assert _topic_of(p) in {SCENE_TOPIC, CURVE_TOPIC, SERIES_TOPIC}, \
            f"{p}: not a view channel"
    known = set().union(*SERIES_NAMES.values())
    prefix = f"{SERIES_TOPIC}.values."
    for p in paths:
        if p.startswith(prefix):
            name = p.removeprefix(prefix)
            assert name in known, f"{p}: no plant has {name}"
        elif p.startswith(f"{SERIES_TOPIC}."):
            assert p.removeprefix(f"{SERIES_TOPIC}.") in ("trial", "step", "plant_time"), p
        elif p.startswith(f"{CURVE_TOPIC}."):
            from irl.messages import CurvePoint

            assert p.removeprefix(f"{CURVE_TOPIC}.") in CurvePoint.model_fields, p


@pytest.mark.parametrize("bad, why", [
    ({"value": "/irl/x/plant/state.x"}, "not a view channel"),
    ({"value": "/plant/series.values.theta"}, "no plant has"),
])
def test_the_checks_catch_a_bad_path(bad, why, monkeypatch, tmp_path):
    """The check above fails on a bus topic or a value name no plant has."""
    d = _layout()
    plot = next(c for i, c in d["configById"].items() if i.startswith("Plot!"))
    plot["paths"].append({**bad, "enabled": True, "timestampMethod": "receiveTime"})
    bad_file = tmp_path / "irl.json"
    bad_file.write_text(json.dumps(d))
    monkeypatch.setattr(sys.modules[__name__], "LAYOUT", bad_file)
    with pytest.raises(AssertionError, match=why):
        test_every_topic_is_a_view_channel_and_every_value_a_plants()
