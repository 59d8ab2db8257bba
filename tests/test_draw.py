"""The plants' pictures (core/plants/draw.py) put each part where the state says."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

import irl.core.plants.gym_env  # noqa: F401  (registers the environments)
from irl.core.plants import draw


def _where(img: np.ndarray, color) -> tuple[float, float]:
    """Mean (column, row) of the pixels of exactly ``color``."""
    rows, cols = np.nonzero(np.all(img == np.array(color, dtype=np.uint8), axis=-1))
    assert len(rows) > 0, f"no pixel of {color}"
    return float(cols.mean()), float(rows.mean())


def test_the_cart_sits_at_z_and_the_pole_points_along_omega() -> None:
    left = _where(draw.cartpole([-1.0, 0, 0, 0]), draw.CART)[0]
    right = _where(draw.cartpole([1.0, 0, 0, 0]), draw.CART)[0]
    assert right - left == pytest.approx(2 * 480 / (2 * 2.4 + 1.0), abs=1.5)  # 2 m apart
    cart_row = _where(draw.cartpole([0.0, 0, 0, 0]), draw.CART)[1]
    up = _where(draw.cartpole([0.0, 0, 0.0, 0]), draw.POLE)
    down = _where(draw.cartpole([0.0, 0, np.pi, 0]), draw.POLE)
    tilted = _where(draw.cartpole([0.0, 0, np.pi / 2, 0]), draw.POLE)
    assert up[1] < cart_row < down[1]  # omega = 0 is upright (rows grow downwards)
    assert tilted[0] > 240 + 20  # omega > 0 leans towards +z


def test_the_lift_s_load_is_where_its_links_end() -> None:
    base = np.array([160.0, 160.0])
    up = np.array(_where(draw.lift([0.0, 0.0, 0.0]), draw.LOAD))
    np.testing.assert_allclose(up - base, [0.0, -3 * 320 / 7.0], atol=1.5)  # 3 m straight up
    bent = np.array(_where(draw.lift([np.pi / 2, np.pi, np.pi / 2]), draw.LOAD))
    np.testing.assert_allclose(bent - base, [2 * 320 / 7.0, 320 / 7.0], atol=1.5)


def test_mimo_s_bars_follow_its_outputs() -> None:
    img = draw.mimo([1.0, -1.0, 0.0, 0.5, 0.5])
    h = img.shape[0]
    cols = np.nonzero(np.all(img == np.array(draw.CART, dtype=np.uint8), axis=-1))
    first, second = cols[0][cols[1] < 160], cols[0][cols[1] >= 160]
    assert first.mean() < h / 2 + 8 < second.mean()  # z1 above the zero line, z2 below


@pytest.mark.parametrize("env_id", ["irl/CartPoleSwingUp-v0", "irl/Weightlifting-v0",
                                    "irl/NarendraMIMO-v0"])
def test_every_plant_env_renders_rgb_arrays_that_change_as_it_moves(env_id) -> None:
    env = gymnasium.make(env_id, render_mode="rgb_array")
    env.reset(seed=3)
    a = env.render()
    for _ in range(5):
        env.step(env.action_space.sample())
    b = env.render()
    assert a.dtype == np.uint8 and a.ndim == 3 and a.shape[2] == 3 and a.shape == b.shape
    assert not np.array_equal(a, b)
