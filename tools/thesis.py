"""The thesis's figures per plant, where the tools compare with them: the threshold of
chapter 7, the thesis's mean trials to it (10 runs: 7.2.3, 7.3.3, 7.4.3) and the plots' range."""

from __future__ import annotations

from typing import Any

FIGURES: dict[str, dict[str, Any]] = {
    "cartpole": {"title": "Cart-Pole Swing-Up", "threshold": 0.75, "ylim": (-1.5, 1.1),
                 "thesis": {"rawc": 2000, "rawc_lambda": 1500, "sirawc": 750,
                            "sirawc_lambda": 650, "irawc": 120, "irawc_lambda": 80}},
    "weightlifting": {"title": "Robot Weightlifting", "threshold": 7.5, "ylim": (-10.0, 10.5),
                      "thesis": {"rawc": 2300, "irawc": 700, "sirawc": 1200, "ilrawc": 230,
                                 "ilrawc_lambda": 170}},
    "mimo": {"title": "Narendra's MIMO", "threshold": -0.115, "ylim": (-2.0, 0.0),
             "thesis": {"irawc": 200, "sirawc": 4000, "rawc": "> 10000"},
             # 7.4.3's second level: RAWC's average when stopped at trial 10 000.
             "thesis_at": {-0.129: {"irawc": 150, "sirawc": 2000, "rawc": 10000}}},
}


def threshold(plant: str) -> float | None:
    """Chapter 7's average reinforcement to reach on ``plant`` (None for a plant it lacks)."""
    return FIGURES.get(plant, {}).get("threshold")


def ylim(plant: str) -> tuple[float, float] | None:
    return FIGURES.get(plant, {}).get("ylim")
