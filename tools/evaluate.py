"""``irl evaluate``: learned MIMO policies (irl train's ``.weights.json``) off the learning run.

``mimo-robustness``, in the manner of 7.4.3 (after [32]): the policy learned on the nominal
plant drives plants whose thirteen alpha parameters are each multiplied by an independent
U(1 - p, 1 + p), p up to 20 %, following the deterministic reference (xi = 1). The policy acts
with theta(x; w), its mean action, without exploration. Per p: the average reward per step
(one 200-step trial per plant) over ``plants`` random plants, its worst plant, and the nominal
plant for comparison.

``mimo-gap``: what the average reward *during learning* (the thesis's figure: stochastic
reference, exploring actions) is made of. One policy, the nominal plant, four conditions: the
reference with xi = 1 or xi ~ U(0, 2), and actions theta(x) or u ~ N(theta(x), the run's
variance). The differences price the exploration noise and the reference's randomness. A last
row gives a yardstick no learner has: a model-based greedy controller that knows the plant's
equations and the reference's phase (``model_based_trial``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydantic import ValidationError

from irl.core.config import ConfigError, RunConfig, error_line
from irl.core.plants.mimo import MIMOParams, NarendraMIMO, dynamics, reference
from irl.tools.files import not_of_kind, read_json

WEIGHTS_JSON = "a `.weights.json` of `irl train`"


def _trial(plant: NarendraMIMO, policy, seed: int = 0,
           rng: np.random.Generator | None = None) -> float:
    """One trial's reward per step: mean actions theta(x), or draws from the policy given rng."""
    x, _ = plant.reset(seed=seed)
    total, n = 0.0, 0
    while True:
        res = plant.step(policy.theta(x) if rng is None else policy.act(x, rng).u)
        total, n, x = total + res.reward, n + 1, res.obs
        if res.terminated or res.truncated:
            return total / n


def _load(path: str):
    """(config, policy with the learned actor, the file's content) of a MIMO weights file."""
    d = read_json(path, WEIGHTS_JSON)
    try:
        cfg = RunConfig.from_recorded(d["config"])
        actor = np.asarray(d["actor"], dtype=float)
    except ValidationError as e:
        raise ConfigError(f"{path} is not {WEIGHTS_JSON}: {error_line(e)}") from None
    except (KeyError, TypeError, ValueError) as e:
        raise not_of_kind(path, WEIGHTS_JSON, e) from None
    if cfg.plant.name != "mimo":
        raise ConfigError(f"{path}: not a MIMO run ({cfg.plant.name})")
    from irl.core.policy import make_policy  # torch: only once the file is good

    policy = make_policy(cfg, NarendraMIMO(cfg.plant.params))
    try:
        policy.actor.set_flat(actor)
    except ValueError as e:  # weights of another actor
        raise not_of_kind(path, WEIGHTS_JSON, e) from None
    return cfg, policy, d


def mimo_robustness(paths: list[str], levels=(0.0, 0.05, 0.1, 0.2), plants: int = 30,
                    seed: int = 0) -> str:
    lines = ["| policy (seed, trials learned) | alpha mismatch | mean reward per step | "
             "worst plant |", "|---|---|---|---|"]
    for p in paths:
        cfg, policy, d = _load(p)
        nominal = dataclasses.replace(cfg.plant.params, deterministic_reference=True)
        rng = np.random.default_rng(seed)
        for rel in levels:
            params = [nominal] if rel == 0 else [nominal.perturbed(rng, rel) for _ in range(plants)]
            r = np.array([_trial(NarendraMIMO(q), policy) for q in params])
            name = f"{cfg.algorithm.name} (seed {cfg.seed}, {d['trials']} trials)"
            what = ("nominal" if rel == 0 else
                    f"each alpha x U({1 - rel:.2f}, {1 + rel:.2f}), {plants} plants")
            lines.append(f"| {name} | {what} | {r.mean():.4f} | {r.min():.4f} |")
    return "\n".join(lines)


def model_based_trial(params: MIMOParams, seed: int = 0, grid: int = 161) -> float:
    """Reward per step of a greedy controller that knows B.3's equations and the phases k.

    Each step it picks, on a grid of the normalised cube, the u that brings z1 to the
    z^d_{t+1,1} it is shown, and the z2 that u fixes one step later (through z3) to the mean
    of z^d_{t+2,2} over the next xi ~ U(0, 2) (xi = 1 on the deterministic reference). It
    needs no learning and sees more than a policy does (k, the model): its cost shows how well
    the plant can be made to track under our reading of B.3, not what a learner can reach
    (and, being greedy, it is no strict bound either).
    """
    plant = NarendraMIMO(params)
    g = np.linspace(-1.0, 1.0, grid)
    U = np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)
    A = U * np.asarray(params.a_scale)
    xis = np.ones(1) if params.deterministic_reference else np.linspace(0.0, 2.0, 41)
    plant.reset(seed=seed)
    total, n = 0.0, 0
    while True:
        Z = dynamics(plant.z, A, params)  # z_{t+1} for every candidate
        z2_after = dynamics(Z, np.zeros(2), params)[:, 1]  # z_{t+2,2}: depends on z_{t+1,3} only
        target2 = np.mean([reference(plant.k + np.array([0.0, xi]))[1] for xi in xis])
        J = (Z[:, 0] - reference(plant.k)[0]) ** 2 + (z2_after - target2) ** 2
        res = plant.step(U[int(np.argmin(J))])
        total, n = total + res.reward, n + 1
        if res.terminated or res.truncated:
            return total / n


def mimo_gap(paths: list[str], trials: int = 20, seed: int = 0) -> str:
    """Reward per step of each policy under the four conditions of the module doc; the
    stochastic ones average ``trials`` trials (reference and noise seeded from ``seed``)."""
    head = ("| policy (seed, trials learned) | xi = 1, theta(x) | xi = 1, exploring | "
            "xi ~ U(0, 2), theta(x) | xi ~ U(0, 2), exploring |")
    lines = [head, "|---|---|---|---|---|"]
    for p in paths:
        cfg, policy, d = _load(p)
        cells = []
        for det in (True, False):
            plant = NarendraMIMO(dataclasses.replace(cfg.plant.params, deterministic_reference=det))
            for explore in (False, True):
                n = 1 if det and not explore else trials  # the only deterministic condition
                rng = np.random.default_rng(seed) if explore else None
                cells.append(np.mean([_trial(plant, policy, seed + i, rng) for i in range(n)]))
        tag = "" if cfg.algorithm.minibatch == 32 else f", minibatch {cfg.algorithm.minibatch}"
        name = (f"{cfg.algorithm.name} (seed {cfg.seed}, {d['trials']} trials, "
                f"variance {cfg.distribution.variance:g}{tag})")
        lines.append(f"| {name} | " + " | ".join(f"{c:.4f}" for c in cells) + " |")
    det, rand = (MIMOParams(deterministic_reference=d) for d in (True, False))
    mb = [model_based_trial(det),
          np.mean([model_based_trial(rand, seed + i) for i in range(trials)])]
    lines.append("| model-based greedy controller (knows the plant and the phases k) | "
                 f"{mb[0]:.4f} | - | {mb[1]:.4f} | - |")
    return "\n".join(lines)
