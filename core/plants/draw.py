"""Pictures of the plants from their states, as RGB arrays (``render_mode="rgb_array"``).

Pure functions of a state: the gymnasium environments render with them, and the recordings'
videos (``irl replay video``) draw each recorded state the same way. Pillow (which matplotlib
already needs) rasterises; a frame is ``(height, width, 3)`` uint8.

* The cart-pole (7.2, B.1): the track with its bounds at +-z_max, the cart at z, the pole of
  length 2 l at the angle omega from the upward vertical (omega = 0 is up, 7.2.2's reward
  cos omega).
* The lift (7.3, B.2): three 1 m links from the base, each at its absolute angle alpha_i from
  the upward vertical, clockwise (the observation's convention), and the load at the end.
* MIMO (7.4, B.3): the two outputs z_1, z_2 against their references, as bars on [-2, 2].
"""

from __future__ import annotations

import math

import numpy as np
from PIL import Image, ImageDraw

BG, INK, CART, POLE, BOUND, LOAD = ((250, 250, 247), (40, 40, 40), (60, 110, 180),
                                    (200, 120, 40), (190, 40, 40), (120, 60, 150))


def _canvas(size: tuple[int, int]) -> tuple[Image.Image, ImageDraw.ImageDraw]:
    img = Image.new("RGB", size, BG)
    return img, ImageDraw.Draw(img)


def _caption(d: ImageDraw.ImageDraw, text: str | None) -> None:
    if text:
        d.text((6, 4), text, fill=INK)


def cartpole(state, z_max: float = 2.4, l: float = 0.5, size=(480, 240),  # noqa: E741
             caption: str | None = None) -> np.ndarray:
    """The cart-pole at ``state = [z, z_dot, omega, omega_dot]``."""
    w, h = size
    img, d = _canvas(size)
    span = 2 * z_max + 1.0  # metres across, a margin beyond each bound
    px = w / span
    ground = int(h * 0.72)

    def X(z: float) -> float:
        return w / 2 + z * px

    d.line([(X(-z_max - 0.4), ground), (X(z_max + 0.4), ground)], fill=INK, width=2)
    for zb in (-z_max, z_max):
        d.line([(X(zb), ground - 0.5 * px), (X(zb), ground + 6)], fill=BOUND, width=3)
    z, omega = float(state[0]), float(state[2])
    cw, ch = 0.5 * px, 0.25 * px
    d.rectangle([X(z) - cw / 2, ground - ch, X(z) + cw / 2, ground], fill=CART)
    pivot = (X(z), ground - ch)
    tip = (pivot[0] + 2 * l * px * math.sin(omega), pivot[1] - 2 * l * px * math.cos(omega))
    d.line([pivot, tip], fill=POLE, width=max(3, int(0.05 * px)))
    r = max(3, int(0.06 * px))
    d.ellipse([pivot[0] - r, pivot[1] - r, pivot[0] + r, pivot[1] + r], fill=INK)
    _caption(d, caption)
    return np.asarray(img)


def lift(state, size=(320, 320), caption: str | None = None) -> np.ndarray:
    """The arm at ``state = [alpha_1, alpha_2, alpha_3, ...]`` (absolute angles from the upward
    vertical, clockwise): three 1 m links, the load at the end."""
    w, h = size
    img, d = _canvas(size)
    px = min(w, h) / 7.0  # the arm reaches 3 m each way
    x, y = w / 2, h / 2
    d.ellipse([x - 6, y - 6, x + 6, y + 6], fill=INK)  # the base joint
    for i in range(3):
        a = float(state[i])
        nx, ny = x + px * math.sin(a), y - px * math.cos(a)
        d.line([(x, y), (nx, ny)], fill=CART, width=5)
        d.ellipse([nx - 4, ny - 4, nx + 4, ny + 4], fill=INK)
        x, y = nx, ny
    d.ellipse([x - 9, y - 9, x + 9, y + 9], fill=LOAD)
    _caption(d, caption)
    return np.asarray(img)


def mimo(state, size=(320, 200), caption: str | None = None) -> np.ndarray:
    """MIMO at ``state = [z1, z2, z3, zd1, zd2]``: each output as a bar on [-2, 2], its
    reference as a line across it."""
    w, h = size
    img, d = _canvas(size)
    mid, half = h / 2 + 8, h / 2 - 24

    def Y(v: float) -> float:
        return mid - max(-2.0, min(2.0, v)) / 2.0 * half

    d.line([(20, mid), (w - 20, mid)], fill=INK, width=1)
    for j, cx in enumerate((w / 3, 2 * w / 3)):
        z, ref = float(state[j]), float(state[3 + j])
        d.rectangle([cx - 25, min(Y(z), mid), cx + 25, max(Y(z), mid)], fill=CART)
        d.line([(cx - 40, Y(ref)), (cx + 40, Y(ref))], fill=BOUND, width=3)
        d.text((cx - 20, h - 14), f"z{j + 1} {z:+.2f}", fill=INK)
    _caption(d, caption)
    return np.asarray(img)


def frame(plant_name: str, state, params=None, caption: str | None = None) -> np.ndarray:
    """The picture of ``plant_name``'s ``state`` (one of the thesis's three plants)."""
    if plant_name == "cartpole":
        kw = {} if params is None else {"z_max": params.z_max, "l": params.l}
        return cartpole(state, caption=caption, **kw)
    if plant_name == "weightlifting":
        return lift(state, caption=caption)
    if plant_name == "mimo":
        return mimo(state, caption=caption)
    raise ValueError(f"no picture for plant {plant_name!r}")
