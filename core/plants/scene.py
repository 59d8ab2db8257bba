"""The plants as Foxglove scenes (``foxglove.SceneUpdate``) and as plot-ready named values.

Pure functions of a state, like ``draw.py``'s pictures and with its geometry and colours: the live
Foxglove server, the recordings' ``/scene`` channel and ``irl replay scene`` build their scenes
here. The frame is ``plant``: x to the right, z up, y into the screen, metres.

* The cart-pole (7.2, B.1): the track with its bounds at +-z_max, the cart at z, the pole of
  length 2 l at the angle omega from the upward vertical, clockwise (draw.py's convention).
* The lift (7.3, B.2): three 1 m links from the base at their absolute angles alpha_i from the
  upward vertical, clockwise, the joints and the load at the end.
* MIMO (7.4, B.3): the outputs z_1, z_2 as bars, their references as lines across them.
* A gym plant: the state vector as bars, one per component.

The named values (``series``) are what a plot wants per control instant: the plant's outputs
(and MIMO's references), the reward and (cart-pole) the force applied, by the names of
``SERIES_NAMES``; a gym plant's are x0, x1, ... and the reward.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from foxglove.messages import (
    Color,
    CubePrimitive,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    Vector3,
)

from irl.core.plants.draw import BOUND, CART, INK, LOAD, POLE

FRAME = "plant"
# What ``series`` names per plant; a gym plant's are its state's components x0, x1, ...
SERIES_NAMES: dict[str, tuple[str, ...]] = {
    "cartpole": ("z", "omega", "force", "reward"),
    "weightlifting": ("alpha1", "alpha2", "alpha3", "reward"),
    "mimo": ("z1", "z2", "ref1", "ref2", "reward"),
}


def _color(rgb: tuple[int, int, int], a: float = 1.0) -> Color:
    return Color(r=rgb[0] / 255, g=rgb[1] / 255, b=rgb[2] / 255, a=a)


def _pose(x: float = 0.0, z: float = 0.0) -> Pose:
    return Pose(position=Vector3(x=x, y=0.0, z=z), orientation=Quaternion(w=1.0))


def _cube(x: float, z: float, sx: float, sz: float, rgb, sy: float = 0.2) -> CubePrimitive:
    return CubePrimitive(pose=_pose(x, z), size=Vector3(x=sx, y=sy, z=sz), color=_color(rgb))


def _line(points: Sequence[tuple[float, float]], rgb, thickness: float) -> LinePrimitive:
    return LinePrimitive(type=LinePrimitiveLineType.LineStrip, pose=_pose(), thickness=thickness,
                         points=[Point3(x=x, y=0.0, z=z) for x, z in points],
                         color=_color(rgb))


def _sphere(x: float, z: float, d: float, rgb) -> SpherePrimitive:
    return SpherePrimitive(pose=_pose(x, z), size=Vector3(x=d, y=d, z=d), color=_color(rgb))


def _text(x: float, z: float, text: str) -> TextPrimitive:
    return TextPrimitive(pose=_pose(x, z), billboard=True, font_size=14.0,
                         scale_invariant=True, color=_color(INK), text=text)


def pole_tip(z: float, omega: float, l: float, pivot_height: float) -> tuple[float, float]:  # noqa: E741
    """Where the cart-pole's tip is in the frame: 2 l from the pivot at omega, clockwise."""
    return z + 2 * l * math.sin(omega), pivot_height + 2 * l * math.cos(omega)


CART_W, CART_H = 0.5, 0.25  # metres, as draw.py


# Each plant's primitives, as SceneEntity's keyword arguments (its id among them): ``scene`` adds
# the frame, the time stamp and the caption (the messages are immutable once built).
Primitives = dict


def cartpole_entity(x: Sequence[float], z_max: float = 2.4, l: float = 0.5) -> Primitives:  # noqa: E741
    z, omega = float(x[0]), float(x[2])
    track = _line([(-z_max - 0.4, 0.0), (z_max + 0.4, 0.0)], INK, 0.02)
    pole = _line([(z, CART_H), pole_tip(z, omega, l, CART_H)], POLE, 0.05)
    return dict(
        id="cartpole", lines=[track, pole],
        cubes=[_cube(-z_max, 0.25, 0.04, 0.5, BOUND), _cube(z_max, 0.25, 0.04, 0.5, BOUND),
               _cube(z, CART_H / 2, CART_W, CART_H, CART, sy=0.3)],
        spheres=[_sphere(z, CART_H, 0.1, INK)],
    )


def lift_entity(x: Sequence[float]) -> Primitives:
    pts = [(0.0, 0.0)]
    for i in range(3):  # 1 m links at absolute angles from the upward vertical, clockwise
        px, pz = pts[-1]
        pts.append((px + math.sin(float(x[i])), pz + math.cos(float(x[i]))))
    return dict(
        id="arm", lines=[_line(pts, CART, 0.08)],
        spheres=[_sphere(px, pz, 0.14, INK) for px, pz in pts[:-1]]
        + [_sphere(*pts[-1], 0.25, LOAD)],
    )


def _bars(values: Sequence[float], refs: Sequence[float] | None, entity: str) -> Primitives:
    cubes, lines = [], []
    for j, v in enumerate(values):
        cx = 1.0 * j - 0.5 * (len(values) - 1)
        v = max(-2.0, min(2.0, float(v)))  # as draw.py: the plot's range is [-2, 2]
        cubes.append(_cube(cx, v / 2, 0.5, max(abs(v), 1e-3), CART))
        if refs is not None:
            r = float(refs[j])
            lines.append(_line([(cx - 0.4, r), (cx + 0.4, r)], BOUND, 0.04))
    return dict(id=entity, cubes=cubes, lines=lines)


def entity(plant: str, x: Sequence[float], params=None) -> Primitives:
    """The primitives of ``plant``'s state ``x`` (``params``: the plant's, for the
    cart-pole's z_max and l)."""
    if plant == "cartpole":
        kw = {} if params is None else {"z_max": params.z_max, "l": params.l}
        return cartpole_entity(x, **kw)
    if plant == "weightlifting":
        return lift_entity(x)
    if plant == "mimo":
        return _bars(x[:2], x[3:5], "mimo")
    return _bars(x, None, "state")  # a gym plant: its (normalised) state vector


def scene(plant: str, x: Sequence[float], params=None, caption: str = "",
          stamp_ns: int = 0) -> SceneUpdate:
    """One ``SceneUpdate`` with the plant's entity and a caption above it; the entity's id is
    fixed per plant, so each update replaces the last one."""
    texts = [_text(0.0, 2.6, caption)] if caption else []
    e = SceneEntity(frame_id=FRAME, timestamp=Timestamp(stamp_ns // 1_000_000_000,
                                                        stamp_ns % 1_000_000_000),
                    texts=texts, **entity(plant, x, params))
    return SceneUpdate(entities=[e])


def series(plant: str, x: Sequence[float], reward: float | None,
           force: float | None = None) -> dict[str, float]:
    """The named values of one control instant, from the state alone (a recorder sees the
    actions and states of a run in arrival order, which may differ between runs; the state's
    own values are the same): what the instant lacks (the reward of a trial's first state) is
    left out."""
    out: dict[str, float] = {}
    if plant == "cartpole":
        out = {"z": x[0], "omega": x[2]}
        if force is not None:
            out["force"] = force
    elif plant == "weightlifting":
        out = {f"alpha{i + 1}": x[i] for i in range(3)}
    elif plant == "mimo":
        out = {"z1": x[0], "z2": x[1], "ref1": x[3], "ref2": x[4]}
    else:
        out = {f"x{i}": v for i, v in enumerate(x)}
    if reward is not None:
        out["reward"] = reward
    return {k: float(v) for k, v in out.items()}
