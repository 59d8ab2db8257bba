"""Learner process: holds the database, runs the internal loop, publishes the actor's weights.

``lockstep``: for each transition, the whole intensity of Table 7.2 step 4 runs, then the
weights (version = transitions processed) and statistics go out.
``realtime``: the internal loop runs in minibatch chunks as fast as the CPU allows, up to the
step's intensity; a transition arriving mid-work first publishes the weights reached so far,
and the unfinished remainder is dropped (it would otherwise pile up without bound).
"""

from __future__ import annotations

import os
import time

import numpy as np

from core.algorithms import Algorithm, Transition, make_algorithm
from core.config import RunConfig
from core.runner import build_plant
from core.seeding import derive_seeds
from messages import TransitionMsg
from services.bus import Bus
from services.runtime import StopFlag, setup_logging


def run(cfg: RunConfig) -> None:
    log = setup_logging("learner")
    stop = StopFlag()
    import torch

    torch.set_num_threads(1)  # one core for learning, the other for control
    if cfg.clock == "realtime":
        os.nice(10)  # control deadlines come first
    bus = Bus(cfg, "learner")
    inbox = bus.subscribe("explorer/transition")
    bus.serve_latest("learner/weights")  # a (re)started explorer asks for the newest weights
    bus.declare_alive()
    try:
        if bus.wait_alive(["recorder"], timeout=60, stop=stop):
            _loop(cfg, bus, inbox, stop, log)
    finally:
        bus.close()


def _to_transition(m: TransitionMsg, algo: Algorithm) -> Transition | None:
    x, u, xn = np.asarray(m.x), np.asarray(m.u), np.asarray(m.x_next)
    p = algo.plant
    if x.shape != (p.state_dim,) or xn.shape != (p.state_dim,) or u.shape != (p.action_dim,):
        return None
    return Transition(x, u, m.r, xn, m.logphi, m.terminal, m.trial)


def _loop(cfg: RunConfig, bus: Bus, inbox, stop: StopFlag, log) -> None:
    plant = build_plant(cfg)
    algo = make_algorithm(cfg, plant, derive_seeds(cfg.seed)["learner"])
    lockstep = cfg.clock == "lockstep"
    chunk = cfg.algorithm.minibatch
    plant_time, owed, done = 0.0, 0, 0
    t_rate, n_rate, rate = time.monotonic(), 0, 0.0

    def publish() -> None:
        nonlocal t_rate, n_rate, rate
        bus.publish("learner/weights", plant_time, version=algo.n_observed,
                    algorithm=algo.name, n_params=algo.actor.n_params,
                    weights=algo.actor.get_flat().tolist())
        now = time.monotonic()
        if now - t_rate > 1.0:
            rate = (algo.total_updates - n_rate) / (now - t_rate)
            t_rate, n_rate = now, algo.total_updates
        st = algo.step_stats
        k = max(st.updates, 1)
        db = getattr(algo, "db", None)
        bus.publish("learner/stats", plant_time, version=algo.n_observed,
                    db_size=len(db) if db is not None else 0, updates=done, owed=owed_step,
                    total_updates=algo.total_updates, mean_abs_td=st.sum_abs_td / k,
                    mean_rho=st.sum_rho / k, updates_per_s=rate)

    owed_step = 0
    publish()  # version 0: the initial weights
    pending = False
    while True:
        if stop() and (not lockstep or inbox.q.empty()):
            break
        wait = 0.2 if (lockstep or owed == 0) else 0
        msg = inbox.get(TransitionMsg, cfg.run_id, timeout=wait)
        if msg is None:
            if owed > 0:  # realtime: one chunk of the internal loop, then look again
                n = algo.update(min(owed, chunk))
                owed -= n
                done += n
                if owed == 0:
                    publish()
                    pending = False
            continue
        tr = _to_transition(msg, algo)
        if tr is None:
            inbox.reject("transition of wrong shape")
            continue
        if pending:  # realtime: a new five interrupts the last step's work
            publish()
        plant_time = msg.plant_time
        owed_step = owed = algo.observe(tr)
        done = 0
        if lockstep:
            algo.update(owed)
            done, owed = owed, 0
            publish()
        else:
            pending = True
            if owed == 0:
                publish()
                pending = False
    log.info("stopped: %d transitions, %d sample updates", algo.n_observed, algo.total_updates)
